"""Desired joint trajectories for any arm: read, named, sampled on the trial grid, checked.

A trajectory is first a set of :class:`Waypoints` (what a ``trajectory_msgs/JointTrajectory``
says, or a recorded demonstration), then a :class:`~ilc_ros.core.trajectory.Reference` sampled on
``t_k = k dt``, k = 0..N, with ``N dt`` = the last waypoint's time.

Sources
    :func:`read_trajectory_yaml`: a JointTrajectory in YAML exactly as ``ros2 topic pub`` takes
    it (and as ``ros2 topic echo --once`` prints it). :func:`read_trajectory_bag`: the
    ``joint_states`` of a recorded MCAP bag, smoothed and reduced to waypoints.
    :func:`named_trajectory`: ``'kuc1991'`` (the paper's cosines, analytic) and ``'default'`` (a
    smooth excitation sized from a robot's limits, analytic).

Interpolation (:func:`interpolate`, :func:`sample`)
    A piecewise quintic with a knot at every waypoint, continuous in position, velocity and
    acceleration (C2), passing through every waypoint at its time and honouring every velocity
    and acceleration a point gives. What no point gives (all of it when only positions are
    given) is chosen to minimise the integral of the squared jerk, with velocity and acceleration
    zero at both ends unless the first or last point says otherwise: the trial starts at rest
    with no torque step. With positions only this is the clamped quintic interpolating spline
    (``make_interp_spline(k=5)`` with first and second derivatives zero at both ends; the tests
    hold the two equal), and with two waypoints the minimum-jerk move
    ``q0 + (q1 - q0)(10 s^3 - 15 s^4 + 6 s^5)``. Named trajectories are analytic: sampled
    exactly, without a spline.

Before the first point
    The plant starts each trial at the first waypoint's position. A first point after t = 0
    holds that position, at rest, until its time (its velocity and acceleration, if given, must
    then be zero).

Limits (:func:`check_limits`)
    Position, velocity and effort along the sampled reference; the effort by inverse dynamics
    (Pinocchio's RNEA with the model's armature) plus viscous damping and Coulomb friction.

Every user mistake raises :class:`~ilc_ros.core.errors.TrajectoryError` (an ``IlcConfigError``)
with one line naming the file, the point or message, the field, the joint and the value.
"""

from dataclasses import dataclass
import difflib
import functools
import hashlib
import math
from pathlib import Path

import numpy as np
import yaml

from ilc_ros.core.errors import BagError, TrajectoryError, TrajectoryLimitError
from ilc_ros.core.trajectory import Reference

NS = 1_000_000_000
MAX_YAML_BYTES = 4 * 1024 * 1024    # ~15 000 points of 7 joints with velocities; ~6 s to parse
MAX_POINTS = 100_000
MAX_JOINTS = 256
MAX_BAG_MESSAGES = 500_000          # ~80 min of joint_states at 100 Hz (~2 min to read)

KUC1991_JOINT_NAMES = ('joint1', 'joint2', 'joint3')
KUC1991_DURATION = 6.0              # s, four periods of 1.5 s (section IV of the paper)
DEFAULT_DURATION = 4.0              # s
DEFAULT_RANGE_FRACTION = 0.25       # amplitude <= this fraction of the half range
DEFAULT_VELOCITY_FRACTION = 0.25    # peak speed <= this fraction of the velocity limit
DEFAULT_UNBOUNDED_AMPLITUDE = 0.5   # rad (or m) for a joint without position limits
DEFAULT_CYCLES = (2, 3, 4)          # sine periods over the duration, by joint (cycled)

BAG_SPACING = 0.1                   # s between the waypoints taken from a demonstration
BAG_CUTOFF = 6.0                    # Hz, the demonstration's low-pass (zero phase) cut-off


@dataclass(frozen=True, eq=False)
class Waypoints:
    """What a JointTrajectory (or a recorded demonstration) says, before sampling.

    Attributes
    ----------
    joint_names : tuple of str
        Column order of the arrays; unique names.
    times : ndarray, shape (m,)
        Time from the trial start (s), strictly increasing, ``times[0] >= 0``, m >= 2.
    positions : ndarray, shape (m, n)
        Joint positions (rad or m).
    velocities, accelerations : ndarray, shape (m, n), or None
        Given derivatives (rad/s, rad/s^2); None when no point gives any. A row of NaN is a point
        that gives none (the message's empty array): the spline chooses it.
    source : str
        Where it came from: a file name, ``'text'``, ``'bag:NAME'``, ``'named:kuc1991'``.
    notes : tuple of str
        What was ignored or decided while reading (one line each), for the user to see.
    analytic : callable or None
        ``f(t) -> (q, dq, ddq)``, each (len(t), n) in ``joint_names`` order, for trajectories
        known in closed form (named ones): :func:`sample` evaluates it exactly instead of a
        spline; the arrays above are then a dense description of it.
    """

    joint_names: tuple
    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray = None
    accelerations: np.ndarray = None
    source: str = ''
    notes: tuple = ()
    analytic: object = None

    def __post_init__(self):
        names = tuple(self.joint_names)
        object.__setattr__(self, 'joint_names', names)
        object.__setattr__(self, 'notes', tuple(self.notes))
        if not names or not all(isinstance(n, str) and n for n in names):
            raise TrajectoryError(f'{_label(self.source)}: joint names must be non-empty '
                                  f'strings; got {list(names)}')
        dup = _duplicates(names)
        if dup:
            raise TrajectoryError(f'{_label(self.source)}: joint {dup[0]!r} is named twice')
        times = _frozen(self.times, 'times', _label(self.source))
        if times.ndim != 1 or times.size < 2:
            raise TrajectoryError(f'{_label(self.source)}: a trajectory needs at least two '
                                  f'points; got {times.size}')
        if times[0] < 0.0 or np.any(np.diff(times) <= 0.0):
            raise TrajectoryError(f'{_label(self.source)}: times must start at >= 0 s and '
                                  'strictly increase')
        object.__setattr__(self, 'times', times)
        shape = (times.size, len(names))
        for field in ('positions', 'velocities', 'accelerations'):
            value = getattr(self, field)
            if value is None:
                if field == 'positions':
                    raise TrajectoryError(f'{_label(self.source)}: positions are required')
                continue
            arr = _frozen(value, field, _label(self.source), allow_nan_rows=field != 'positions')
            if arr.shape != shape:
                raise TrajectoryError(f'{_label(self.source)}: {field} must have shape {shape} '
                                      f'(points, joints); got {arr.shape}')
            object.__setattr__(self, field, arr)

    @property
    def n_joints(self):
        """Return the number of joints."""
        return len(self.joint_names)

    @property
    def t_f(self):
        """Return the last waypoint's time (s): the trial duration."""
        return float(self.times[-1])

    def digest(self):
        """Return a sha256 hex digest of what defines the trajectory (names, times, values)."""
        h = hashlib.sha256()
        h.update('\0'.join(self.joint_names).encode())
        h.update(b'\1' + self.source.encode() if self.analytic is not None else b'\1')
        for arr in (self.times, self.positions, self.velocities, self.accelerations):
            h.update(b'\2' if arr is None else np.ascontiguousarray(arr).tobytes())
        return h.hexdigest()


def _frozen(value, field, source, allow_nan_rows=False):
    """Return a read-only float copy of ``value``, refusing non-finite entries."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise TrajectoryError(f'{source}: {field} must be numbers') from None
    if allow_nan_rows and arr.ndim == 2:
        bad = ~np.isfinite(arr) & ~np.isnan(arr).all(axis=1, keepdims=True)
    else:
        bad = ~np.isfinite(arr)
    if np.any(bad):
        raise TrajectoryError(f'{source}: {field} contains NaN or Inf')
    arr.setflags(write=False)
    return arr


def _label(source):
    """Name a trajectory in a message: ``trajectory ur5_wave.yaml``, or ``the trajectory``."""
    return f'trajectory {source}' if source and source != 'text' else 'the trajectory'


def _duplicates(names):
    seen, dup = set(), []
    for n in names:
        if n in seen:
            dup.append(n)
        seen.add(n)
    return dup


def _closest(key, allowed):
    match = difflib.get_close_matches(str(key), allowed, n=1, cutoff=0.6)
    return f' (did you mean {match[0]!r}?)' if match else ''


# ----------------------------------------------------------------------------- YAML


_TOP_KEYS = ('header', 'joint_names', 'points')
_POINT_KEYS = ('positions', 'velocities', 'accelerations', 'effort', 'time_from_start')
_TIME_KEYS = ('sec', 'nanosec')
_HEADER_KEYS = ('stamp', 'frame_id')


def read_trajectory_yaml(path_or_text):
    """Read a ``trajectory_msgs/JointTrajectory`` written in YAML as ``ros2 topic pub`` takes it.

    The form (a ``header`` is allowed and ignored; ``effort`` is ignored with a note)::

        joint_names: [joint1, joint2]
        points:
        - positions: [0.0, 0.0]
          time_from_start: {sec: 0, nanosec: 0}
        - positions: [0.5, -0.3]
          velocities: [0.0, 0.0]          # optional, per point ([] or absent: not given)
          accelerations: [0.0, 0.0]       # optional, per point
          time_from_start: {sec: 2, nanosec: 500000000}

    ``time_from_start`` may omit ``sec`` or ``nanosec`` (0, as ``ros2 topic pub`` fills in).
    Velocities and accelerations are per point, as the message allows: a point that gives none
    leaves them to the spline (see the module docstring). Parsed with PyYAML's safe loader
    (libyaml's when present), one document (a trailing ``---``, as ``ros2 topic echo`` prints,
    is fine), at most ``MAX_YAML_BYTES``, ``MAX_POINTS`` points and ``MAX_JOINTS`` joints.

    Parameters
    ----------
    path_or_text : str or os.PathLike
        A file path, or the YAML text itself (a str holding a newline, or a str that names no
        file and parses as a mapping).

    Returns
    -------
    Waypoints
        With ``source`` the file's name (``'text'`` for text).

    Raises
    ------
    TrajectoryError
        One line naming the file, the point (0-based, as in the list) and the field.
    """
    text, where, source = _yaml_text(path_or_text)
    loader = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)   # SafeConstructor either way
    try:
        docs = [d for d in yaml.load_all(text, Loader=loader) if d is not None]
    except RecursionError:
        raise TrajectoryError(f'{where}: YAML nested too deeply for a JointTrajectory') from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        at = f' at line {mark.line + 1}, column {mark.column + 1}' if mark else ''
        problem = getattr(exc, 'problem', None) or str(exc).splitlines()[0]
        raise TrajectoryError(f'{where}: not valid YAML{at}: {problem}') from None
    if len(docs) != 1:
        raise TrajectoryError(f'{where}: expected one JointTrajectory message, found '
                              f'{len(docs)} YAML documents')
    doc = docs[0]
    if (isinstance(doc, str) and '\n' not in doc and not isinstance(path_or_text, Path)
            and source == 'text'):
        raise TrajectoryError(f'{path_or_text}: no such file (and not a JointTrajectory in '
                              'YAML)')
    return _parse_message(doc, where, source)


def _yaml_text(path_or_text):
    """Return ``(text, where for errors, source)``."""
    is_path = isinstance(path_or_text, Path)
    if not is_path and isinstance(path_or_text, str):
        try:
            is_path = ('\n' not in path_or_text and len(path_or_text) < 4096
                       and Path(path_or_text).is_file())
        except (OSError, ValueError):       # a name too long, a NUL: not a file name
            is_path = False
    elif not is_path:
        try:
            path_or_text = Path(path_or_text)
            is_path = True
        except TypeError:
            raise TrajectoryError(f'a trajectory is a file path or YAML text; got '
                                  f'{type(path_or_text).__name__}') from None
    if not is_path:
        if len(path_or_text.encode('utf-8', 'replace')) > MAX_YAML_BYTES:
            raise TrajectoryError(f'trajectory text is larger than {MAX_YAML_BYTES} bytes')
        return path_or_text, 'trajectory text', 'text'
    path = Path(path_or_text)
    try:
        size = path.stat().st_size
        if size > MAX_YAML_BYTES:
            raise TrajectoryError(f'{path}: {size} bytes is larger than the {MAX_YAML_BYTES} '
                                  'bytes a trajectory file may have')
        text = path.read_bytes().decode('utf-8')
    except FileNotFoundError:
        raise TrajectoryError(f'{path}: no such file') from None
    except IsADirectoryError:
        raise TrajectoryError(f'{path} is a folder, not a trajectory file (a bag? use '
                              'read_trajectory_bag)') from None
    except UnicodeDecodeError:
        raise TrajectoryError(f'{path}: not a text file (not UTF-8)') from None
    except OSError as exc:
        raise TrajectoryError(f'{path}: cannot read: {exc.strerror}') from None
    return text, str(path), path.name


def _check_keys(mapping, allowed, where):
    for key in mapping:
        if key not in allowed:
            raise TrajectoryError(f'{where}: unknown field {key!r}{_closest(key, allowed)}; '
                                  f'the fields are {", ".join(allowed)}')


def _numbers(value, n, where, field, names):
    """Return ``value`` (a list of n numbers) as floats, or None for an empty list."""
    if not isinstance(value, (list, tuple)):
        raise TrajectoryError(f'{where}: {field} must be a list of numbers; got '
                              f'{type(value).__name__} {value!r:.60}')
    if len(value) == 0 and field != 'positions':
        return None
    if len(value) != n:
        raise TrajectoryError(f'{where}: {field} has {len(value)} values but joint_names has {n}')
    out = []
    for j, v in enumerate(value):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise TrajectoryError(f'{where}: {field}[{j}] ({names[j]}) must be a number; got '
                                  f'{v!r:.60}')
        try:
            v = float(v)
        except OverflowError:
            v = math.inf
        if not math.isfinite(v):
            raise TrajectoryError(f'{where}: {field}[{j}] ({names[j]}) is {v} (not finite)')
        out.append(v)
    return out


def _duration_ns(value, where, field):
    if not isinstance(value, dict):
        hint = ''
        if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(
                value) and value >= 0:
            sec = int(value)
            hint = f' (for {value} s write {{sec: {sec}, nanosec: {round((value - sec) * NS)}}})'
        raise TrajectoryError(f'{where}: {field} must be a mapping {{sec: S, nanosec: NS}} as '
                              f'ros2 topic pub takes it; got {value!r:.60}{hint}')
    _check_keys(value, _TIME_KEYS, f'{where}: {field}')
    sec, nsec = value.get('sec', 0), value.get('nanosec', 0)
    for name, v in (('sec', sec), ('nanosec', nsec)):
        if isinstance(v, bool) or not isinstance(v, int):
            raise TrajectoryError(f'{where}: {field}.{name} must be an integer; got {v!r:.60}'
                                  ' (write 1.5 s as {sec: 1, nanosec: 500000000})')
    if not -2**31 <= sec < 2**31:
        raise TrajectoryError(f'{where}: {field}.sec = {sec} is outside int32')
    if not 0 <= nsec < NS:
        raise TrajectoryError(f'{where}: {field}.nanosec = {nsec} is outside [0, 1000000000)')
    return sec * NS + nsec


def _parse_message(doc, where, source):
    if not isinstance(doc, dict):
        raise TrajectoryError(f'{where}: a JointTrajectory is a mapping with joint_names and '
                              f'points; got {type(doc).__name__}')
    _check_keys(doc, _TOP_KEYS, where)
    if 'header' in doc:
        header = doc['header']
        if not isinstance(header, dict):
            raise TrajectoryError(f'{where}: header must be a mapping (stamp, frame_id)')
        _check_keys(header, _HEADER_KEYS, f'{where}: header')
        if 'stamp' in header:
            _duration_ns(header['stamp'], where, 'header.stamp')
    for key in ('joint_names', 'points'):
        if key not in doc:
            raise TrajectoryError(f'{where}: missing field {key!r}')
    names = doc['joint_names']
    if not isinstance(names, list) or not names:
        raise TrajectoryError(f'{where}: joint_names must be a non-empty list of names')
    if len(names) > MAX_JOINTS:
        raise TrajectoryError(f'{where}: {len(names)} joint names; at most {MAX_JOINTS}')
    for j, name in enumerate(names):
        if not isinstance(name, str) or not name:
            raise TrajectoryError(f'{where}: joint_names[{j}] = {name!r} is not a name (quote it '
                                  'if YAML read it as a number or boolean)')
    dup = _duplicates(names)
    if dup:
        raise TrajectoryError(f'{where}: joint {dup[0]!r} appears twice in joint_names')
    points = doc['points']
    if not isinstance(points, list):
        raise TrajectoryError(f'{where}: points must be a list')
    if len(points) > MAX_POINTS:
        raise TrajectoryError(f'{where}: {len(points)} points; at most {MAX_POINTS}')
    if len(points) < 2:
        raise TrajectoryError(f'{where}: a trajectory needs at least two points; got '
                              f'{len(points)}')
    n = len(names)
    times, pos, vel, acc = [], [], [], []
    effort = 0
    for i, point in enumerate(points):
        at = f'{where}: point {i}'
        if not isinstance(point, dict):
            raise TrajectoryError(f'{at}: a point is a mapping (positions, time_from_start, ...);'
                                  f' got {type(point).__name__}')
        _check_keys(point, _POINT_KEYS, at)
        for key in ('positions', 'time_from_start'):
            if key not in point:
                raise TrajectoryError(f'{at}: missing field {key!r}')
        t_ns = _duration_ns(point['time_from_start'], at, 'time_from_start')
        if t_ns < 0:
            raise TrajectoryError(f'{at}: time_from_start is negative ({t_ns / NS:g} s)')
        if times and t_ns <= times[-1]:
            raise TrajectoryError(
                f'{at}: time_from_start {t_ns / NS:.9g} s is not after that of point {i - 1}, '
                f'{times[-1] / NS:.9g} s (times must strictly increase)')
        times.append(t_ns)
        pos.append(_numbers(point['positions'], n, at, 'positions', names))
        vel.append(_numbers(point.get('velocities', []), n, at, 'velocities', names))
        acc.append(_numbers(point.get('accelerations', []), n, at, 'accelerations', names))
        if point.get('effort') not in (None, []):
            if not isinstance(point['effort'], list):
                raise TrajectoryError(f'{at}: effort must be a list')
            effort += 1
    notes = []
    if times[0] > 0:
        notes.append(f'the first point is at {times[0] / NS:.9g} s: the trajectory holds its '
                     'position, at rest, from t = 0 until then')
    if effort:
        notes.append(f'{effort} point(s) give effort: ignored (the controller computes the '
                     'torques)')
    if any(r is not None and any(r) for r in (vel[0], acc[0])):
        notes.append('the first point gives a nonzero velocity or acceleration: the plant '
                     'starts each trial at rest, so the first samples cannot be tracked')
    return Waypoints(joint_names=tuple(names), times=np.array(times, dtype=np.int64) / NS,
                     positions=np.array(pos), velocities=_per_point(vel, n),
                     accelerations=_per_point(acc, n), source=source, notes=tuple(notes))


def _per_point(rows, n):
    """Stack per-point derivative rows (None: not given) into (m, n) with NaN rows, or None."""
    if all(r is None for r in rows):
        return None
    return np.array([[math.nan] * n if r is None else r for r in rows])


# ----------------------------------------------------------------------------- bag


def _bag_topic(reader, topic, where):
    topics = reader.topics
    want = topic if topic.startswith('/') else '/' + topic
    if topic in topics:
        name = topic
    elif want in topics:
        name = want
    else:
        ends = [t for t in topics if t.endswith('/' + topic.lstrip('/'))]
        if len(ends) != 1:
            states = sorted(t for t, ty in topics.items() if ty == 'sensor_msgs/msg/JointState')
            raise TrajectoryError(f'{where} has no topic {topic!r}'
                                  f'{" (several end so: " + str(ends) + ")" if ends else ""}; '
                                  f'its JointState topics: {states or "none"}')
        name = ends[0]
    if topics[name] != 'sensor_msgs/msg/JointState':
        raise TrajectoryError(f'{where}: topic {name} is {topics[name]}, not '
                              'sensor_msgs/msg/JointState')
    return name


def _stamp(ns):
    """Exact text of a stamp in integer nanoseconds: ``1700000000.050000000``."""
    return f'{"-" if ns < 0 else ""}{abs(ns) // NS}.{abs(ns) % NS:09d}'


def _bag_samples(reader, name, joint_names, where):
    """Return ``(names, stamps_ns, positions, velocities or None, notes)`` of a topic."""
    from ilc_ros.bag.trials import finite, stamp_ns

    names = None if joint_names is None else tuple(joint_names)
    stamps, pos, vel = [], [], []
    use_log_time, other, duplicates = None, 0, 0
    try:
        for index, (_, _, log_ns, msg) in enumerate(reader.messages([name])):
            if index >= MAX_BAG_MESSAGES:
                raise TrajectoryError(f'{where}: topic {name} has more than {MAX_BAG_MESSAGES} '
                                      'messages; cut the demonstration out of the bag first')
            msg_names = list(msg.name)
            if names is None:
                if not msg_names or _duplicates(msg_names):
                    raise TrajectoryError(f'{where}: the first {name} message names joints '
                                          f'{msg_names}: give the joint names')
                names = tuple(msg_names)
            if not any(n in msg_names for n in names):
                other += 1              # another publisher's joints (a gripper): not ours
                continue
            if use_log_time is None:
                use_log_time = stamp_ns(msg.header.stamp) == 0
            t_ns = int(log_ns) if use_log_time else stamp_ns(msg.header.stamp)
            at = f'{where}: {name} message {index} (stamp {_stamp(t_ns)} s)'
            missing = [n for n in names if n not in msg_names]
            if missing or _duplicates(msg_names):
                raise TrajectoryError(f'{at} lacks joint(s) {missing}' if missing else
                                      f'{at} names joint {_duplicates(msg_names)[0]!r} twice')
            idx = [msg_names.index(n) for n in names]
            position = list(msg.position)
            if len(position) != len(msg_names):
                raise TrajectoryError(f'{at} has {len(position)} positions for '
                                      f'{len(msg_names)} names')
            if not finite(position[i] for i in idx):
                raise TrajectoryError(f'{at} has a NaN or Inf position')
            if stamps and t_ns < stamps[-1]:
                raise TrajectoryError(f'{at} goes back in time from {_stamp(stamps[-1])} s: '
                                      'stamps must increase')
            if stamps and t_ns == stamps[-1]:
                duplicates += 1
                continue
            velocity = list(msg.velocity)
            ok = len(velocity) == len(msg_names) and finite(velocity[i] for i in idx)
            stamps.append(t_ns)
            pos.append([position[i] for i in idx])
            vel.append([velocity[i] for i in idx] if ok else None)
    except BagError as exc:
        raise TrajectoryError(str(exc)) from None
    notes = []
    if use_log_time:
        notes.append('joint_states are not stamped (header.stamp = 0): the receive times '
                     'in the bag are used')
    if other:
        notes.append(f'{other} message(s) name none of the joints (another publisher): skipped')
    if duplicates:
        notes.append(f'{duplicates} message(s) repeat the stamp before them: dropped')
    if len(stamps) < 2:
        raise TrajectoryError(f'{where}: topic {name} has {len(stamps)} usable message(s) with '
                              f'joints {list(names or ())}; a demonstration needs more')
    velocities = None if any(v is None for v in vel) else np.array(vel)
    return names, np.array(stamps, dtype=np.int64), np.array(pos), velocities, notes


def _smooth(times, values, cutoff, notes, what):
    """Zero-phase low-pass a demonstration: a uniform resample, then a Butterworth filtfilt.

    Returns ``(f, h)``: ``f(t)`` a C2 cubic interpolant of the filtered samples, h their period.
    """
    from scipy.interpolate import make_interp_spline
    from scipy.signal import butter, sosfiltfilt

    steps = np.diff(times)
    h = float(np.median(steps))
    n = int(round(times[-1] / h))
    grid = np.arange(n + 1) * h
    uniform = np.allclose(steps, h, rtol=1e-6, atol=0.0) and len(grid) == len(times)
    x = values if uniform else make_interp_spline(times, values, k=min(3, len(times) - 1))(
        np.minimum(grid, times[-1]))
    if steps.max() > 5.0 * h:
        notes.append(f'the demonstration has a gap of {steps.max():.3f} s (median sample period '
                     f'{h * 1e3:.1f} ms): bridged by a cubic')
    if cutoff is None or cutoff >= 0.45 / h:
        if cutoff is not None:
            notes.append(f'{what} sampled at {1 / h:.1f} Hz: not filtered (cutoff {cutoff} Hz '
                         'above the Nyquist frequency of the recording)')
    else:
        sos = butter(4, cutoff, fs=1.0 / h, output='sos')
        pad = min(3 * (2 * len(sos) + 1), len(x) - 1)
        x = sosfiltfilt(sos, x - x[0], axis=0, padlen=pad) + x[0]
    return make_interp_spline(grid, x, k=min(3, len(grid) - 1)), h


def read_trajectory_bag(bag_path, joint_names=None, topic='joint_states', spacing=BAG_SPACING,
                        cutoff=BAG_CUTOFF, use_velocities=False):
    """Turn a recorded demonstration (the ``joint_states`` of an MCAP bag) into waypoints.

    Times are the messages' header stamps relative to the first one (the bag's receive times
    when the publisher does not stamp); a repeated stamp is dropped, a stamp that goes back is
    refused. The named joints are picked out of each message in any order; messages naming
    none of them (another publisher on the topic) are skipped, one naming only some is refused.

    Smoothing: a quintic through every sample of a 100 Hz demonstration rings, so the positions
    are low-passed (4th-order Butterworth, zero phase, ``cutoff`` Hz, on a uniform resample at
    the median sample period) and taken at waypoints every ``spacing`` s, which :func:`sample`
    joins by the minimum-jerk quintic at rest at both ends. The demonstration is cut to a whole
    number of ``spacing`` (its last partial interval dropped). Measured on synthetic 10 s
    demonstrations written to bags (content 0.2-2 Hz, peak accelerations 0.8-79 rad/s^2), the
    largest acceleration error at 5 ms: with 1e-4 rad of noise 0.08-0.4 rad/s^2 against
    16 rad/s^2 for the quintic through every sample; with 1e-3 rad and 2 ms stamp jitter
    0.8 rad/s^2 against 200; positions within about twice the noise. A slow, noisy
    demonstration does better with ``cutoff=2, spacing=0.2`` (0.2 rad/s^2), which however
    damps 1-2 Hz content (2e-3 rad at 1 Hz, 0.25 rad at 2 Hz on a 0.5 rad motion). Using the
    bag's velocities, even filtered the same way, made the result worse in that measurement,
    so they are honoured only with ``use_velocities``.

    Parameters
    ----------
    bag_path : str or os.PathLike
        Bag folder or ``.mcap`` file.
    joint_names : sequence of str, optional
        Joints to take (default: those of the first message, in its order).
    topic : str
        The JointState topic (relative names also match a namespaced one, if unique).
    spacing : float
        Seconds between waypoints (> 0).
    cutoff : float or None
        Low-pass cut-off (Hz); None: no filtering (waypoints taken from the raw samples).
    use_velocities : bool
        Also honour the (equally filtered) recorded velocities at the waypoints; they must be in
        every message and agree with the positions' derivative (within 20 % rms per joint).

    Returns
    -------
    Waypoints
        ``source`` ``'bag:<name>'``; ``notes`` says what was skipped or decided.
    """
    where = str(bag_path)
    for label, value in (('spacing', spacing), ('cutoff', cutoff)):
        if value is None and label == 'cutoff':
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                math.isfinite(value) and value > 0.0):
            raise TrajectoryError(f'{label} must be a finite number > 0; got {value!r}')
    from ilc_ros.bag.reader import open_bag
    try:
        reader = open_bag(bag_path)
    except BagError as exc:
        raise TrajectoryError(str(exc)) from None
    name = _bag_topic(reader, topic, where)
    names, stamps, pos, vel, notes = _bag_samples(reader, name, joint_names, where)
    rel_ns = stamps - stamps[0]
    t = rel_ns / NS
    spacing_ns = int(round(spacing * NS))
    k = int(rel_ns[-1] // spacing_ns)
    if k < 1:
        raise TrajectoryError(f'{where}: the demonstration lasts {t[-1]:.3f} s, less than one '
                              f'waypoint spacing ({spacing} s)')
    knots = np.arange(k + 1) * spacing_ns / NS
    if rel_ns[-1] - k * spacing_ns:
        notes.append(f'the last {(rel_ns[-1] - k * spacing_ns) / NS:.3f} s (less than one '
                     f'spacing) are dropped: the trajectory ends at {knots[-1]:.9g} s')
    smooth, h = _smooth(t, pos, cutoff, notes, 'the demonstration')
    positions = smooth(knots)
    speed = np.abs(smooth.derivative()(knots[[0, -1]]))
    peak = np.abs(smooth.derivative()(np.arange(0.0, knots[-1], h))).max(axis=0)
    for end, row in (('start', speed[0]), ('end', speed[1])):
        j = int(np.argmax(row / np.maximum(peak, 1e-12)))
        if row[j] > 0.05 * peak[j] and row[j] > 1e-3:
            notes.append(f'the demonstration is moving at its {end} ({names[j]} at '
                         f'{row[j]:.3g}/s): the trajectory is brought to rest there')
    velocities = None
    if use_velocities:
        if vel is None:
            raise TrajectoryError(f'{where}: use_velocities needs a finite velocity for every '
                                  f'joint in every {name} message')
        vsmooth, _ = _smooth(t, vel, cutoff, [], 'the velocities')
        grid = np.arange(0.0, knots[-1], h)
        meas, deriv = vsmooth(grid), smooth.derivative()(grid)
        rms = np.sqrt(np.mean((meas - deriv) ** 2, axis=0))
        scale = np.sqrt(np.mean(deriv ** 2, axis=0))
        for j in range(len(names)):
            if rms[j] > 0.2 * scale[j] + 1e-3:
                raise TrajectoryError(
                    f'{where}: the recorded velocity of {names[j]} disagrees with its positions '
                    f'(rms difference {rms[j]:.3g}/s, rms speed {scale[j]:.3g}/s)')
        velocities = vsmooth(knots)
    elif vel is not None:
        notes.append('the recorded velocities are not used (use_velocities=False)')
    return Waypoints(joint_names=names, times=knots, positions=positions, velocities=velocities,
                     source=f'bag:{Path(bag_path).name}', notes=tuple(notes))


# ----------------------------------------------------------------------------- interpolation


@functools.lru_cache(maxsize=1)
def _unit_jerk_gram():
    """Return ``(H, Q)``: the quintic on [0, 1] and its jerk cost, from its end values.

    ``c = H x`` maps the end values ``x = (p0, v0, a0, p1, v1, a1)`` to the monomial
    coefficients c0..c5; the squared jerk ``(6 c3 + 24 c4 s + 60 c5 s^2)^2`` integrates over
    [0, 1] to ``x^T Q x`` (both 6x6).
    """
    m_end = np.array([[1.0, 1.0, 1.0], [3.0, 4.0, 5.0], [6.0, 12.0, 20.0]])
    # residuals at s = 1 after the s = 0 part: R = L x
    lower = np.array([[-1.0, -1.0, -0.5, 1.0, 0.0, 0.0],
                      [0.0, -1.0, -1.0, 0.0, 1.0, 0.0],
                      [0.0, 0.0, -1.0, 0.0, 0.0, 1.0]])
    h = np.zeros((6, 6))
    h[0, 0], h[1, 1], h[2, 2] = 1.0, 1.0, 0.5
    h[3:] = np.linalg.solve(m_end, lower)
    gram = np.array([[36.0, 72.0, 120.0], [72.0, 192.0, 360.0], [120.0, 360.0, 720.0]])
    return h, h[3:].T @ gram @ h[3:]


def _knot_derivatives(times, positions, velocities, accelerations):
    """Complete the knot velocities and accelerations (m, n): given ones kept, the rest chosen.

    Unknowns minimise the integral of the squared jerk of the C2 piecewise quintic; a first or
    last point's unknown velocity or acceleration is zero (rest at the ends).
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.linalg import spsolve

    m, n = positions.shape
    vel = np.zeros((m, n)) if velocities is None else np.nan_to_num(velocities, nan=0.0)
    acc = np.zeros((m, n)) if accelerations is None else np.nan_to_num(accelerations, nan=0.0)
    v_known = np.zeros(m, bool) if velocities is None else ~np.isnan(velocities).any(axis=1)
    a_known = np.zeros(m, bool) if accelerations is None else ~np.isnan(
        accelerations).any(axis=1)
    v_known[[0, -1]] = a_known[[0, -1]] = True      # given, or zero (rest at the ends)
    known = np.column_stack([np.ones(m, bool), v_known, a_known]).reshape(-1)
    if known.all():
        return vel, acc
    _, q_unit = _unit_jerk_gram()
    h = np.diff(times)
    # Segment cost in physical time: h^-5 x_hat^T Q x_hat, x_hat = (p, v h, a h^2, ...).
    scale = np.stack([np.ones_like(h), h, h * h, np.ones_like(h), h, h * h], axis=1)
    blocks = q_unit[None] * scale[:, :, None] * scale[:, None, :] / h[:, None, None] ** 5
    base = 3 * np.arange(m - 1)
    rows = (base[:, None, None] + np.arange(6)[None, :, None]) + np.zeros((1, 1, 6), int)
    cols = (base[:, None, None] + np.arange(6)[None, None, :]) + np.zeros((1, 6, 1), int)
    big = coo_matrix((blocks.ravel(), (rows.ravel(), cols.ravel())), shape=(3 * m, 3 * m))
    big = big.tocsr()
    x = np.stack([positions, vel, acc], axis=1).reshape(3 * m, n)
    unknown = np.flatnonzero(~known)
    kn = np.flatnonzero(known)
    lhs = big[unknown][:, unknown].tocsc()
    rhs = -(big[unknown][:, kn] @ x[kn])
    sol = spsolve(lhs, rhs)
    x[unknown] = sol.reshape(len(unknown), n)
    x = x.reshape(m, 3, n)
    return x[:, 1], x[:, 2]


def quintic_hermite(times, positions, velocities, accelerations):
    """Return the piecewise quintic with these values at the knots (a ``scipy`` ``PPoly``).

    What ``BPoly.from_derivatives`` builds from ``[q, dq, ddq]`` at every knot (the tests hold
    the two equal), vectorised: from_derivatives loops in Python over the intervals (6 s for
    30 000 points; this takes milliseconds).

    Parameters
    ----------
    times : ndarray, shape (m,)
        Knots (s), strictly increasing.
    positions, velocities, accelerations : ndarray, shape (m, n)
        Values at the knots.

    Returns
    -------
    scipy.interpolate.PPoly
        Vector valued (n), C2 at the knots, extrapolating the end pieces.
    """
    from scipy.interpolate import PPoly

    hermite, _ = _unit_jerk_gram()
    h = np.diff(times)[:, None]
    # End values scaled to the unit interval, (6, m - 1, n); monomial coefficients back in s.
    ends = np.stack([positions[:-1], velocities[:-1] * h, accelerations[:-1] * h * h,
                     positions[1:], velocities[1:] * h, accelerations[1:] * h * h])
    unit = np.einsum('ij,jkn->ikn', hermite, ends)
    coeffs = unit / h[None] ** np.arange(6)[:, None, None]
    return PPoly(coeffs[::-1], times)


def interpolate(waypoints):
    """Return the continuous trajectory of ``waypoints``: ``f(t) -> (q, dq, ddq)``.

    Parameters
    ----------
    waypoints : Waypoints
        The points; see the module docstring for the spline.

    Returns
    -------
    callable
        ``f(t)`` for t (s) array_like, shape (k,), in [0, t_f]; returns three arrays (k, n) in
        ``waypoints.joint_names`` order: position, velocity, acceleration.

    Raises
    ------
    TrajectoryError
        If the first point is after t = 0 and gives a nonzero velocity or acceleration (the
        trajectory holds the first position before it).
    """
    if waypoints.analytic is not None:
        return waypoints.analytic
    t = waypoints.times
    vel, acc = _knot_derivatives(t, waypoints.positions, waypoints.velocities,
                                 waypoints.accelerations)
    t0 = t[0]
    if t0 > 0.0 and (np.any(vel[0] != 0.0) or np.any(acc[0] != 0.0)):
        raise TrajectoryError(
            f'{_label(waypoints.source)}: the first point is at t = {t0:.9g} s and the '
            'trajectory holds its position from t = 0; its velocities and accelerations must '
            'then be zero (or start the trajectory at t = 0)')
    poly = quintic_hermite(t, waypoints.positions, vel, acc)
    d1, d2 = poly.derivative(1), poly.derivative(2)
    p0, t_end = waypoints.positions[0], t[-1]

    def evaluate(times):
        times = np.asarray(times, dtype=float).reshape(-1)
        tt = np.clip(times, t0, t_end)
        q, dq, ddq = poly(tt), d1(tt), d2(tt)
        before = times < t0
        if np.any(before):
            q[before], dq[before], ddq[before] = p0, 0.0, 0.0
        return q, dq, ddq
    return evaluate


def _grid(t_f, dt, source):
    """Return N with ``N dt == t_f`` (within 1e-9 relative), refusing otherwise."""
    if isinstance(dt, bool) or not isinstance(dt, (int, float, np.floating)) or not (
            math.isfinite(dt) and dt > 0.0):
        raise TrajectoryError(f'sample time dt must be a finite number > 0 s; got {dt!r}')
    n = int(round(t_f / dt))
    if n < 1 or abs(n * dt - t_f) > 1e-9 * max(1.0, t_f):
        lo = max(1, math.floor(t_f / dt)) * dt
        hi = max(1, math.ceil(t_f / dt)) * dt
        near = f'{lo:.9g} s' if lo == hi else f'{lo:.9g} s or {hi:.9g} s'
        raise TrajectoryError(
            f'{source}: the last time {t_f:.9g} s is not a whole number of samples '
            f'dt = {dt:g} s; make it {near}')
    return n


def column_order(names, joint_names, source='the trajectory', locked=None):
    """Return the indices that put columns named ``names`` in ``joint_names`` order.

    Raises
    ------
    TrajectoryError
        Naming the joints the trajectory has but the robot does not control (or locks), and
        the controlled joints the trajectory lacks.
    """
    joint_names = tuple(joint_names)
    dup = _duplicates(joint_names)
    if dup:
        raise TrajectoryError(f'joint {dup[0]!r} is listed twice among the controlled joints')
    locked = dict.fromkeys(locked or ())
    extra = [n for n in names if n not in joint_names]
    for name in extra:
        if name in locked:
            raise TrajectoryError(f'{source} moves joint {name!r}, which is locked; add it to '
                                  'the controlled joints or drop it from the trajectory')
    if extra:
        raise TrajectoryError(
            f'{source} names joint(s) {extra} that the robot does not control'
            f'{_closest(extra[0], joint_names)}; controlled: {list(joint_names)}')
    missing = [n for n in joint_names if n not in names]
    if missing:
        raise TrajectoryError(f'{source} gives no positions for controlled joint(s) {missing}; '
                              f'it names {list(names)}')
    return [list(names).index(n) for n in joint_names]


def sample(waypoints, dt, joint_names=None, locked=None):
    """Sample waypoints on ``t_k = k dt``, k = 0..N, ``N dt`` = the last waypoint's time.

    Parameters
    ----------
    waypoints : Waypoints
        The trajectory (analytic ones are evaluated exactly, others splined; see the module
        docstring).
    dt : float
        Sample period (s), > 0.
    joint_names : sequence of str, optional
        Column order of the result (the robot's controlled joints); default
        ``waypoints.joint_names``. Each must be in the trajectory, and the trajectory may name
        no other joint.
    locked : iterable of str, optional
        The robot's locked joints, only to say so when the trajectory moves one.

    Returns
    -------
    Reference
        N + 1 samples of q (rad), dq (rad/s), ddq (rad/s^2), columns in ``joint_names`` order.

    Raises
    ------
    TrajectoryError
        For dt <= 0, a last time that is not a whole number of dt (naming the nearest valid
        times), unknown or missing joints.
    """
    if not isinstance(waypoints, Waypoints):
        raise TrajectoryError(f'sample needs Waypoints; got {type(waypoints).__name__}')
    order = column_order(waypoints.joint_names,
                         waypoints.joint_names if joint_names is None else joint_names,
                         _label(waypoints.source), locked)
    n = _grid(waypoints.t_f, dt, _label(waypoints.source))
    q, dq, ddq = interpolate(waypoints)(np.arange(n + 1) * dt)
    return Reference(dt=float(dt), q=q[:, order], dq=dq[:, order], ddq=ddq[:, order])


# ----------------------------------------------------------------------------- limits


@functools.lru_cache(maxsize=1)
def rnea_includes_armature():
    """Whether ``pin.rnea`` adds ``model.armature * ddq`` (it does in Pinocchio 3 and 4.1).

    Probed once on a one-joint model with no link inertia, so the check keeps holding for
    another Pinocchio version instead of assuming.
    """
    import pinocchio as pin

    model = pin.Model()
    joint = model.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), 'probe')
    model.appendBodyToJoint(joint, pin.Inertia.Zero(), pin.SE3.Identity())
    model.armature = np.array([2.0])
    tau = pin.rnea(model, model.createData(), np.zeros(1), np.zeros(1), np.ones(1))
    return bool(abs(tau[0] - 2.0) < 1e-12)


def inverse_dynamics(model, q, dq, ddq, damping=None, friction=None):
    """Joint torques (forces) along a sampled trajectory: RNEA + armature + damping + friction.

    ``tau = M(q) ddq + C(q, dq) dq + g(q) + armature ddq + damping dq + friction sign(dq)``;
    ``sign(0) = 0``: at rest, Coulomb friction holds whatever it must up to its level, so no
    torque is needed to overcome it. Model with ``nq == nv`` or continuous joints (cos, sin).

    Parameters
    ----------
    model : pinocchio.Model
        The arm, armature set, gravity set.
    q, dq, ddq : ndarray, shape (k, nv)
        Samples (rad, rad/s, rad/s^2, or m for prismatic joints).
    damping, friction : array_like, shape (nv,), optional
        Viscous (N m s/rad) and Coulomb (N m) coefficients; default zero.

    Returns
    -------
    ndarray, shape (k, nv)
        Torques (N m) or forces (N).
    """
    import pinocchio as pin

    data = model.createData()
    q, dq, ddq = (np.atleast_2d(np.asarray(a, dtype=float)) for a in (q, dq, ddq))
    extra_armature = None if rnea_includes_armature() else np.asarray(model.armature)
    config = _configurations(model, q)
    tau = np.empty_like(dq)
    for k in range(len(dq)):
        tau[k] = pin.rnea(model, data, config[k], dq[k], ddq[k])
    if extra_armature is not None:
        tau += extra_armature * ddq
    if damping is not None:
        tau += np.asarray(damping, dtype=float) * dq
    if friction is not None:
        tau += np.asarray(friction, dtype=float) * np.sign(dq)
    return tau


def _configurations(model, q):
    """Map joint coordinates (k, nv) to Pinocchio configurations (k, nq)."""
    if model.nq == model.nv:
        return q
    out = np.zeros((len(q), model.nq))
    for joint in model.joints[1:]:
        iq, iv, nq, nv = joint.idx_q, joint.idx_v, joint.nq, joint.nv
        if nq == nv:
            out[:, iq:iq + nq] = q[:, iv:iv + nv]
        elif nq == 2 and nv == 1:                   # continuous revolute: (cos, sin)
            out[:, iq], out[:, iq + 1] = np.cos(q[:, iv]), np.sin(q[:, iv])
        else:
            raise TrajectoryError(f'joint {model.names[joint.id]} ({joint.shortname()}) is not '
                                  'a one-coordinate joint')
    return out


def _joint_units(model, names):
    """Return per joint (position, velocity, effort) unit strings, prismatic or revolute."""
    units = []
    for name in names:
        shortname = ''
        if model.existJointName(name):
            shortname = model.joints[model.getJointId(name)].shortname()
        if 'Prismatic' in shortname or shortname.startswith('JointModelP'):
            units.append(('m', 'm/s', 'N'))
        else:
            units.append(('rad', 'rad/s', 'N m'))
    return units


def _pair(value, limit):
    """Format value and limit with enough digits to tell them apart."""
    for digits in range(4, 13):
        a, b = f'{value:.{digits}g}', f'{limit:.{digits}g}'
        if a != b:
            return a, b
    return a, b


def check_limits(reference, arm, source=None):
    """Refuse a sampled trajectory that leaves a joint's position, velocity or effort limit.

    The effort is the inverse dynamics along the reference (:func:`inverse_dynamics`: RNEA with
    the model's armature, plus ``arm.damping`` dq and ``arm.friction`` sign(dq)). Every sample
    is checked; the earliest violation is reported, with the worst one of that joint and kind.

    Parameters
    ----------
    reference : Reference
        Columns in ``arm.joint_names`` order (as :func:`sample` with the arm's joint names gives).
    arm : object
        With ``joint_names``, ``lower``, ``upper``, ``velocity_limits``, ``effort_limits``,
        ``damping``, ``friction`` (arrays (n,), inf where no limit) and ``model`` (a
        ``pin.Model`` with armature), as :class:`ilc_ros.core.models.robot.ArmModel`.
    source : str, optional
        Named at the start of the message (the trajectory's file).

    Raises
    ------
    TrajectoryLimitError
        e.g. ``joint2 exceeds its effort limit at t = 1.235 s: 210.4 N m > 186.4 N m (peak
        250.3 N m at t = 1.500 s)``; the attributes hold joint, kind, time, value and limit.
    TrajectoryError
        If the reference and the arm disagree on the number of joints.
    """
    names = tuple(arm.joint_names)
    n = len(names)
    if reference.n_joints != n or arm.model.nv != n:
        raise TrajectoryError(f'the trajectory has {reference.n_joints} joints, the robot '
                              f'{n} ({list(names)}; its model {arm.model.nv})')
    arrays = {}
    for field in ('lower', 'upper', 'velocity_limits', 'effort_limits', 'damping', 'friction'):
        arr = np.array(getattr(arm, field), dtype=float).reshape(-1)
        if arr.shape != (n,) or np.any(np.isnan(arr)):
            raise TrajectoryError(f'arm.{field} must be {n} numbers; got {arr.tolist()}')
        arrays[field] = arr
    tau = inverse_dynamics(arm.model, reference.q, reference.dq, reference.ddq,
                           arrays['damping'], arrays['friction'])
    units = _joint_units(arm.model, names)
    times = reference.times
    checks = (   # (kind, value, excess > 0 where violated, limit, unit index, words, op)
        ('position', reference.q, arrays['lower'] - reference.q, arrays['lower'], 0,
         'goes below its lower position limit', '<'),
        ('position', reference.q, reference.q - arrays['upper'], arrays['upper'], 0,
         'exceeds its upper position limit', '>'),
        ('velocity', reference.dq, np.abs(reference.dq) - arrays['velocity_limits'],
         arrays['velocity_limits'], 1, 'exceeds its velocity limit', '>'),
        ('effort', tau, np.abs(tau) - arrays['effort_limits'], arrays['effort_limits'], 2,
         'exceeds its effort limit', '>'),
    )
    first = None
    for order, (kind, value, excess, limit, unit, words, op) in enumerate(checks):
        with np.errstate(invalid='ignore'):
            tol = 1e-9 * np.maximum(1.0, np.where(np.isfinite(limit), np.abs(limit), 0.0))
            bad = np.nan_to_num(excess, nan=-1.0, neginf=-1.0) > tol
        if not bad.any():
            continue
        k = int(np.argmax(bad.any(axis=1)))
        j = int(np.argmax(bad[k]))
        if first is None or k < first[0]:
            first = (k, order, j, kind, value, excess, limit, unit, words, op)
    if first is None:
        return
    k, _, j, kind, value, excess, limit, unit, words, op = first
    worst = int(np.argmax(excess[:, j]))
    u = units[j][unit]
    shown = value[k, j] if kind == 'position' else abs(value[k, j])
    peak = value[worst, j] if kind == 'position' else abs(value[worst, j])
    lim = limit[j]
    a, b = _pair(shown, lim)
    decimals = max(3, int(math.ceil(-math.log10(reference.dt))))
    message = (f'{names[j]} {words} at t = {times[k]:.{decimals}f} s: {a} {u} {op} {b} {u}')
    if worst != k:
        message += f' (peak {_pair(peak, lim)[0]} {u} at t = {times[worst]:.{decimals}f} s)'
    if source:
        message = f'trajectory {source}: {message}'
    raise TrajectoryLimitError(message, joint=names[j], kind=kind, time=float(times[k]),
                               value=float(value[k, j]), limit=float(lim))


# ----------------------------------------------------------------------------- named


def kuc_trajectory(t):
    """Desired joint trajectory of Kuc, Nam and Lee, section IV.

    Parameters
    ----------
    t : array_like, shape (n,)
        Time since the trial start (s), 0 <= t <= 6 in the paper.

    Returns
    -------
    q, dq, ddq : ndarray, shape (n, 3)
        Position (rad), velocity (rad/s), acceleration (rad/s^2).
    """
    t = np.asarray(t, dtype=float).reshape(-1)
    w = 4.0 * np.pi / 3.0
    amp = np.array([np.pi / 3, -np.pi / 3, np.pi / 2])
    offset = np.array([0.0, -np.pi / 4, 0.0])
    c = np.cos(w * t)[:, None]
    s = np.sin(w * t)[:, None]
    return amp * c + offset, -w * amp * s, -w * w * amp * c


def _window_sines(duration, cycles, home, amplitude):
    """``home + A sin(2 pi c t / T) (1 - cos(2 pi t / T)) / 2`` and its two derivatives.

    Position, velocity and acceleration are zero-offset at both ends (t = 0 and t = T): the
    window and its slope vanish there, and the sine vanishes where the window's curvature
    does not.
    """
    cycles = np.asarray(cycles, dtype=float)

    def f(t):
        t = np.asarray(t, dtype=float).reshape(-1)[:, None]
        w, o = 2.0 * np.pi * cycles / duration, 2.0 * np.pi / duration
        s, ds, dds = np.sin(w * t), w * np.cos(w * t), -w * w * np.sin(w * t)
        g = 0.5 * (1.0 - np.cos(o * t))
        dg, ddg = 0.5 * o * np.sin(o * t), 0.5 * o * o * np.cos(o * t)
        return (home + amplitude * s * g, amplitude * (ds * g + s * dg),
                amplitude * (dds * g + 2.0 * ds * dg + s * ddg))
    return f


def _limits_array(value, n, name, default):
    if value is None:
        return np.full(n, default)
    arr = np.array(value, dtype=float).reshape(-1)
    if arr.shape != (n,) or np.any(np.isnan(arr)):
        raise TrajectoryError(f'{name} must be {n} numbers (inf where none); got {value!r:.80}')
    return arr


def named_trajectory(name, joint_names=None, lower=None, upper=None, velocity_limits=None,
                     duration=None, description_dt=0.05, home=None):
    """Return a bundled trajectory as analytic :class:`Waypoints` (sampled exactly).

    ``'kuc1991'``
        The cosines of Kuc, Nam and Lee (1991), section IV (:func:`kuc_trajectory`), for three
        joints (``joint_names`` labels them; default ``joint1..joint3``), 6 s by default. Sampled
        at dt it equals ``ilc_ros.systems.kuc1991.core.trajectory.sample_reference`` bit for bit.
        It starts at rest in velocity but not in acceleration, as in the paper.
    ``'default'``
        A smooth excitation for any robot, from its limits: joint i moves about its home (the
        middle of its position range, or 0 where it has none, clipped into the range) by
        ``A_i sin(2 pi c_i t / T) (1 - cos(2 pi t / T)) / 2`` with c_i = 2, 3, 4, 2, ... periods,
        at rest (zero velocity and acceleration) at both ends. ``A_i`` is at most
        ``DEFAULT_RANGE_FRACTION`` of the half range (``DEFAULT_UNBOUNDED_AMPLITUDE`` without
        position limits) and keeps the peak speed within ``DEFAULT_VELOCITY_FRACTION`` of the
        velocity limit. 4 s by default. Efforts are not known here: check with
        :func:`check_limits`.

    Parameters
    ----------
    name : str
        ``'kuc1991'`` or ``'default'``.
    joint_names : sequence of str
        The joints, in the order of the limit arrays (required for ``'default'``).
    lower, upper, velocity_limits : array_like, shape (n,), optional
        Position limits (rad or m, -inf/inf where none) and velocity limits (inf where none),
        for ``'default'``.
    duration : float, optional
        Trial length (s).
    description_dt : float
        Spacing (s) of the dense waypoints that describe the analytic trajectory.
    home : array_like, shape (n,), optional
        The pose ``'default'`` moves about (a bundled robot's comfortable pose), instead of
        the middle of the ranges; the amplitude keeps within 90 % of the room to each limit.

    Returns
    -------
    Waypoints
        ``analytic`` set; ``source`` ``'named:<name>'`` with its parameters.
    """
    if name == 'kuc1991':
        names = KUC1991_JOINT_NAMES if joint_names is None else tuple(joint_names)
        if len(names) != 3:
            raise TrajectoryError(f'trajectory kuc1991 moves three joints; got {len(names)} '
                                  f'names {list(names)}')
        t_f = KUC1991_DURATION if duration is None else duration
        func, source = kuc_trajectory, f'named:kuc1991:{t_f!r}'
    elif name == 'default':
        if joint_names is None:
            raise TrajectoryError('trajectory default needs the joint names and limits of the '
                                  'robot')
        names = tuple(joint_names)
        n = len(names)
        lo = _limits_array(lower, n, 'lower', -np.inf)
        hi = _limits_array(upper, n, 'upper', np.inf)
        vmax = _limits_array(velocity_limits, n, 'velocity_limits', np.inf)
        bad = [names[j] for j in range(n) if not lo[j] < hi[j] or not vmax[j] > 0.0]
        if bad:
            raise TrajectoryError(f'trajectory default: joint {bad[0]!r} has no room to move '
                                  '(lower >= upper or velocity limit <= 0)')
        t_f = DEFAULT_DURATION if duration is None else duration
        _check_duration(t_f, name)
        bounded = np.isfinite(lo) & np.isfinite(hi)
        unb = DEFAULT_UNBOUNDED_AMPLITUDE
        with np.errstate(invalid='ignore'):
            amp = np.where(bounded, DEFAULT_RANGE_FRACTION * 0.5 * (hi - lo), unb)
            if home is None:
                # Both limits: the middle; one or none: 0, kept 2 A away from a single limit.
                home = np.where(bounded, 0.5 * (lo + hi),
                                np.clip(0.0, lo + 2 * unb, hi - 2 * unb))
            else:
                # A given pose (a bundled robot's): the amplitude keeps inside the limits.
                home = _limits_array(home, n, 'home', 0.0)
                room = np.minimum(home - lo, hi - home)
                amp = np.minimum(amp, np.where(np.isfinite(room), 0.9 * room, amp))
        cycles = np.array([DEFAULT_CYCLES[j % len(DEFAULT_CYCLES)] for j in range(n)])
        # Peak |velocity| of the unit shape, on a fine grid (it is smooth: 1e-4 relative).
        shape = _window_sines(t_f, cycles, np.zeros(n), np.ones(n))
        peak = np.abs(shape(np.linspace(0.0, t_f, 4001))[1]).max(axis=0)
        amp = np.minimum(amp, DEFAULT_VELOCITY_FRACTION * vmax / peak)
        func = _window_sines(t_f, cycles, home, amp)
        source = f'named:default:{t_f!r}'
    else:
        raise TrajectoryError(f'unknown trajectory {name!r}{_closest(name, NAMED)}; named '
                              f'trajectories: {", ".join(NAMED)}')
    _check_duration(t_f, name)
    m = max(2, int(math.ceil(t_f / description_dt)) + 1)
    times = np.linspace(0.0, t_f, m)
    q, dq, ddq = func(times)
    return Waypoints(joint_names=names, times=times, positions=q, velocities=dq,
                     accelerations=ddq, source=source, analytic=func)


def _check_duration(t_f, name):
    if isinstance(t_f, bool) or not isinstance(t_f, (int, float, np.floating)) or not (
            math.isfinite(t_f) and t_f > 0.0):
        raise TrajectoryError(f'trajectory {name}: duration must be a finite number > 0 s; '
                              f'got {t_f!r}')


NAMED = ('kuc1991', 'default')
