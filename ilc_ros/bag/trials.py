"""The trials of a recorded run, as every system's analysis sees them (ROS-free).

:func:`load_trials` reads what the shared trial protocol records (:mod:`ilc_ros.interface`):
one trial per ``ilc/reference`` message, the plant's verdict (``<plant>/trial``) and the
controller's figures (``<controller>/iteration``) matched to it by start stamp, and the run's
settings from the bag's custom data. :meth:`BagTrials.locate` bins a sample stamp into
``(trial, k)``; :meth:`BagTrials.samples` yields the first well-formed message per sample, so
junk recorded from a stray publisher (off-grid, outside every trial, NaN, wrong names) never
replaces the real sample of a trial. :attr:`Trial.reason` says why a trial did not complete
(the plant's abort, the controller's stop, a recording cut short); such a trial has no figures
in any analysis, and :func:`skipped_line` is the line the summaries print about them.
"""

from dataclasses import dataclass, field
import json
import math

import numpy as np

from ilc_ros import interface
from ilc_ros.bag.reader import open_bag
from ilc_ros.core.errors import BagError

NS = 1_000_000_000


def recorded_settings(custom_data, executable):
    """Return ``(settings, source)``: a node's parameters as a bag recorded them.

    ``source`` is ``'read back'`` when the recorder read them from the running node (what it
    ran with, defaults included); ``'start-up'`` when it could not (a node that never answered)
    and the values are those ``ilc_experiment`` started the node with (its resolved parameter
    file and the command line's overrides; parameters left at their defaults are absent); and
    ``None`` with ``{}`` when the bag holds neither.
    """
    try:
        value = json.loads(custom_data.get(f'{executable}.parameters', 'null'))
    except ValueError:
        value = None
    if isinstance(value, dict):
        return value, 'read back'
    out, found = {}, False
    text = custom_data.get('experiment.params_resolved')
    if text:
        import yaml
        try:
            doc = yaml.safe_load(text)
        except yaml.YAMLError:
            doc = None
        for key, body in (doc.items() if isinstance(doc, dict) else ()):
            params = body.get('ros__parameters') if isinstance(body, dict) else None
            if str(key).rstrip('/').rsplit('/', 1)[-1] == executable and isinstance(params, dict):
                out.update(params)
                found = True
    try:
        overrides = json.loads(custom_data.get('experiment.overrides', '{}'))
    except ValueError:
        overrides = {}
    if isinstance(overrides, dict) and isinstance(overrides.get(executable), dict):
        out.update(overrides[executable])
        found = True
    return (out, 'start-up') if found else ({}, None)


def stamp_ns(stamp):
    """Integer nanoseconds of a decoded ``builtin_interfaces/Time`` or ``Duration``."""
    return int(stamp.sec) * NS + int(stamp.nanosec)


@dataclass
class Trial:
    """One trial of a bag.

    Attributes
    ----------
    index : int
        1-based order in the bag (the plant's trial number when nothing was lost).
    start_ns, dt_ns : int
        Trial start (sim time) and sample period.
    names : list of str
        The reference's joint (or coordinate) names.
    positions, velocities : ndarray, shape (n_samples, n)
        The reference.
    status : str
        The plant's verdict message (``complete``, ``aborted: ...``) or ``unknown``.
    status_values : dict
        The verdict's values (JSON decoded).
    figures : dict or None
        The controller's iteration figures, if it learned from the trial.
    stop : dict or None
        The controller's stop report, if it stopped commanding the trial.
    """

    index: int
    start_ns: int
    dt_ns: int
    names: list
    positions: np.ndarray
    velocities: np.ndarray
    status: str = 'unknown'
    status_values: dict = field(default_factory=dict)
    figures: dict = None
    stop: dict = None

    @property
    def n_samples(self):
        """Return the number of samples, N + 1 (samples 0..N)."""
        return len(self.positions)

    @property
    def end_ns(self):
        """Stamp of the last sample."""
        return self.start_ns + (self.n_samples - 1) * self.dt_ns

    @property
    def iteration(self):
        """Return the controller's iteration number (None if it did not learn from the trial)."""
        return None if self.figures is None else int(self.figures['iteration'])

    @property
    def complete(self):
        """Whether the plant reported the trial complete."""
        return self.status == 'complete'

    @property
    def reason(self):
        """Why the trial did not complete, ``''`` when it did (see :func:`incomplete_reason`)."""
        return incomplete_reason(self.status, self.stop)

    @property
    def completed(self):
        """Whether the trial ran in full: the plant reported it complete, nothing stopped it."""
        return not self.reason

    @property
    def times(self):
        """Sample times since the trial start (s)."""
        return np.arange(self.n_samples) * self.dt_ns / NS


@dataclass
class BagTrials:
    """Everything of a bag the analyses share; see the module docstring."""

    path: str
    reader: object
    trials: list
    custom_data: dict
    system: str
    namespace: str
    run: dict = None
    sample_topic: str = None      # the topic whose samples confirmed the trials

    def topic(self, name):
        """Resolve a declared topic name as recorded (relative names: in the namespace)."""
        if name.startswith('/'):
            return name
        ns = self.namespace.rstrip('/')
        return f'{ns}/{name}'

    def settings(self, executable):
        """Return the recorded parameters of a node (:func:`recorded_settings`; ``{}`` if none)."""
        return recorded_settings(self.custom_data, executable)[0]

    def locate(self, stamp):
        """Return ``(trial, k)`` of a sample stamp, or ``(None, None)`` (outside, off-grid)."""
        i = int(np.searchsorted(self._starts, stamp, side='right')) - 1
        if i < 0:
            return None, None
        tr = self.trials[i]
        k, rem = divmod(stamp - tr.start_ns, tr.dt_ns)
        if rem or k >= tr.n_samples:
            return None, None
        return tr, int(k)

    def samples(self, name, parse):
        """Yield ``(trial, k, value)``: the first message per sample that ``parse`` accepts.

        ``parse(msg)`` returns ``(stamp_ns, value)`` or None for a malformed message.
        """
        seen = set()
        topic = self.topic(name)
        if topic not in self.reader.topics:
            return
        for _, _, _, msg in self.reader.messages([topic]):
            parsed = parse(msg)
            if parsed is None:
                continue
            stamp, value = parsed
            tr, k = self.locate(stamp)
            if tr is None or (tr.index, k) in seen:
                continue
            seen.add((tr.index, k))
            yield tr, k, value

    def learned(self):
        """Trials the controller learned from, in order."""
        return [t for t in self.trials if t.figures is not None and t.complete]

    @property
    def _starts(self):
        return np.array([t.start_ns for t in self.trials], dtype=np.int64)


def incomplete_reason(status, stop=None, missing=0, n_samples=None):
    """Say why a trial did not complete, or return ``''`` when it did.

    A trial that did not complete has no figures: every analysis shows its figures as empty
    (NaN) with this reason beside them, and its summaries skip it and say so.

    Parameters
    ----------
    status : str
        The plant's verdict (``complete``, ``aborted: ...``; ``unknown`` when none was recorded).
    stop : dict, optional
        The controller's stop report (``reason``), if it stopped commanding the trial.
    missing : int
        Samples (or commands) of the trial that are not in the bag.
    n_samples : int, optional
        Samples of the trial, for the message.
    """
    if stop is not None:
        return f'stopped by the controller: {stop.get("reason") or stop.get("message") or "?"}'
    if status == 'unknown':
        return 'no verdict from the plant (the recording ends inside the trial)'
    if status != 'complete':
        return status if status.startswith('aborted') else f'aborted: {status}'
    if missing:
        of = f' of {n_samples}' if n_samples is not None else ''
        return f'cut short: {missing}{of} samples or commands are missing in the bag'
    return ''


def reason_kind(reason):
    """Return the kind of a reason of :func:`incomplete_reason` (``aborted``, ``stopped``...)."""
    head = reason.split(':', 1)[0].strip()
    return {'stopped by the controller': 'stopped by the controller',
            'aborted': 'aborted by the plant'}.get(head, head or 'not completed')


def skipped_line(rows, what='trials', limit=4):
    """One line naming the trials that did not complete, grouped by kind; ``''`` if none.

    ``rows`` are ``(number, reason)`` of the trials that did not complete, e.g.
    ``trials 50-60 not completed (stopped by the controller: |det J-hat| ...): skipped``.
    Consecutive numbers with the same kind of reason form one group; a group shows its
    first reason.
    """
    rows = sorted((int(n), r) for n, r in rows)
    if not rows:
        return ''
    groups = []
    for n, reason in rows:
        if groups and groups[-1][1] == n - 1 and reason_kind(groups[-1][2]) == reason_kind(
                reason):
            groups[-1][1] = n
            groups[-1][3] += reason != groups[-1][2]
        else:
            groups.append([n, n, reason, 0])
    parts = []
    for first, last, reason, differ in groups[:limit]:
        span = f'{what[:-1] if first == last else what} {first}' + (
            f'-{last}' if last != first else '')
        parts.append(f'{span} ({reason}' + (', ...)' if differ else ')'))
    more = len(groups) - limit
    if more > 0:
        parts.append(f'{more} more group{"s" if more > 1 else ""}')
    return f'{len(rows)} {what if len(rows) > 1 else what[:-1]} not completed, skipped in ' \
        f'the summaries: ' + '; '.join(parts)


def finite(values):
    """Whether every value of a sequence is a finite number."""
    try:
        return all(math.isfinite(float(v)) for v in values)
    except (TypeError, ValueError):
        return False


def _sample_stamps(reader, topic):
    """Sorted header stamps of every message of ``topic`` (without decoding the rest)."""
    stamps = []
    if topic in reader.topics:
        for _, _, _, msg in reader.messages([topic]):
            try:
                stamps.append(stamp_ns(msg.header.stamp))
            except AttributeError:
                continue
    return np.sort(np.asarray(stamps, dtype=np.int64))


def joint_state_parser(names, fields):
    """Return a parser for :meth:`BagTrials.samples` of sensor_msgs/JointState messages.

    A message is accepted when it names exactly ``names`` (in any order, each once) and every
    field of ``fields`` has one finite value per name; the values come back in ``names``' order.
    """
    def parse(msg):
        msg_names = list(msg.name)
        if sorted(msg_names) != sorted(names) or len(set(msg_names)) != len(names):
            return None
        idx = [msg_names.index(n) for n in names]
        out = []
        for f in fields:
            values = list(getattr(msg, f))
            if len(values) != len(names) or not finite(values):
                return None
            out.append(np.asarray(values, dtype=float)[idx])
        return stamp_ns(msg.header.stamp), out
    return parse


def load_trials(path, allow_truncated=False, expect_system=None, sample_topic=None):
    """Read the trials of a bag (BagError when it is unusable or holds no trial).

    A reference counts as a trial only when a sample of ``sample_topic`` confirms it (a stamp
    on its grid, in its slot), as the controller decides: references a stray publisher sent
    (recorded like everything else) are not trials.

    Parameters
    ----------
    path : str
        Bag folder or ``.mcap`` file.
    allow_truncated : bool
        Read a killed recording up to its last complete chunk.
    expect_system : str, optional
        Raise BagError if the bag records another system.
    sample_topic : str or tuple of str, optional
        Declared name of the plant's sample topic (default: keep every well-formed reference);
        several: the first one the bag records (a controller that frames its own trials
        records its on-grid states on a topic of its own; the robot's samples are off-grid).
    """
    reader = open_bag(path, allow_truncated=allow_truncated)
    custom = dict(reader.custom_data or {})
    system = custom.get('ilc_ros.system', '')
    if expect_system is not None and system and system != expect_system:
        raise BagError(f'{path} records system {system!r}, not {expect_system!r}')
    namespace = custom.get('ilc_ros.namespace', '/') or '/'
    bag = BagTrials(path=str(path), reader=reader, trials=[], custom_data=custom,
                    system=system, namespace=namespace)
    ref_topic = bag.topic(interface.REFERENCE)
    if ref_topic not in reader.topics:
        raise BagError(f'{path} is not an ilc_ros run: it has no {ref_topic} topic '
                       f'(topics: {sorted(reader.topics)})')
    statuses, figures, refs, stops = {}, {}, {}, {}
    wanted = [t for t in (ref_topic, bag.topic(interface.TRIAL_STATUS),
                          bag.topic(interface.METRICS)) if t in reader.topics]
    for topic, _, _, msg in reader.messages(wanted):
        if topic == ref_topic:
            pts = msg.points
            if len(pts) < 2:
                continue
            start, dt = stamp_ns(msg.header.stamp), stamp_ns(pts[1].time_from_start)
            try:
                positions = np.array([p.positions for p in pts], dtype=float)
                velocities = np.array([p.velocities for p in pts], dtype=float)
            except ValueError:
                continue
            if dt <= 0 or positions.ndim != 2 or positions.shape != velocities.shape:
                continue        # malformed (junk): not a trial
            refs.setdefault(start, (dt, list(msg.joint_names), positions, velocities))
            continue
        for status in msg.status:
            if system and status.hardware_id != system:
                continue        # another system's report (a stray publisher): not this run's
            kind = interface.status_kind(status.name)
            values = {kv.key: interface.decode_value(kv.value) for kv in status.values}
            start = values.get('start_ns')
            if kind == interface.TRIAL and isinstance(start, int):
                statuses.setdefault(start, (status.message, values))
            elif kind == interface.ITERATION and isinstance(start, int):
                figures.setdefault(start, values)
            elif kind == interface.STOP and isinstance(start, int):
                stops.setdefault(start, dict(values, message=status.message))
            elif kind == interface.RUN:
                bag.run = dict(values, message=status.message)
    if isinstance(sample_topic, (tuple, list)):
        present = [t for t in sample_topic if bag.topic(t) in reader.topics]
        sample_topic = present[0] if present else sample_topic[-1]
    bag.sample_topic = sample_topic
    stamps = None if sample_topic is None else _sample_stamps(reader, bag.topic(sample_topic))
    end_of_last = None
    for start in sorted(refs):
        dt, names, positions, velocities = refs[start]
        end = start + (len(positions) - 1) * dt
        if stamps is not None:
            lo, hi = np.searchsorted(stamps, [start, end + 1])
            if not np.any((stamps[lo:hi] - start) % dt == 0):
                continue        # no sample of it: a stray reference
        if end_of_last is not None and start <= end_of_last:
            continue            # overlaps the trial before it
        bag.trials.append(Trial(index=len(bag.trials) + 1, start_ns=start, dt_ns=dt,
                                names=names, positions=positions, velocities=velocities))
        end_of_last = end
    if not bag.trials:
        raise BagError(f'{path} holds no trial (no {ref_topic} message with samples)')
    for tr in bag.trials:
        if tr.start_ns in statuses:
            tr.status, tr.status_values = statuses[tr.start_ns]
        tr.figures = figures.get(tr.start_ns)
        tr.stop = stops.get(tr.start_ns)
    return bag
