"""The trials of a joint-space system's bag: states, commands, figures (ROS-free).

What every joint-space system (``kuc1991``, ``arm``) records is the same: the reference
(``ilc/reference``), the measured samples (``joint_states``: position, velocity, and effort =
the torque applied over the previous sample), the commands (``joint_commands``), the plant's
verdicts and the controller's figures. :func:`load_bag` rebuilds every trial from the bag
alone: the feedback torque ``T_e = K e + L de`` with the gains the trial ran with, the
feedforward ``H = T - T_e`` (whatever the learning law), and the figures of
:func:`ilc_ros.core.joint_space.metrics.trial_metrics`. A trial that did not complete has no
figures (its reason instead); :func:`format_table` and :func:`write_csv` say so.
"""

from dataclasses import dataclass, field

import numpy as np

from ilc_ros.bag.trials import incomplete_reason, joint_state_parser, load_trials
from ilc_ros.core.errors import BagError
from ilc_ros.core.joint_space.metrics import METRIC_NAMES, trial_metrics

NS = 1_000_000_000


@dataclass
class TrialData:
    """One trial as recovered from a bag (arrays of shape (n_samples, n_joints))."""

    index: int                    # 1-based order in the bag (the plant's trial number)
    start_ns: int
    dt_ns: int
    q_d: np.ndarray
    dq_d: np.ndarray
    q: np.ndarray                 # NaN where a sample is missing
    dq: np.ndarray
    T: np.ndarray                 # commanded torque, NaN where missing
    applied: np.ndarray           # torque the plant applied over the previous sample
    status: str = 'unknown'       # complete | aborted: ... | unknown
    payload_mass: float = float('nan')
    iteration: int = None         # the controller's iteration number, if it learned from it
    gains: dict = None
    reported: dict = None         # the controller's own figures (from /ilc/metrics)
    metrics: dict = field(default_factory=dict)
    stop: dict = None             # the controller's stop report, if it stopped the trial
    r: np.ndarray = None          # commanded positions (a position-controlled robot), else None

    @property
    def reason(self):
        """Why the trial did not complete (``''`` if it did): the plant's abort, missing data."""
        commands = self.T if self.r is None else self.r
        missing = int(np.sum(np.isnan(self.q).any(axis=1) | np.isnan(commands).any(axis=1)))
        return incomplete_reason(self.status, self.stop, missing, len(self.q))

    @property
    def complete(self):
        """Whether every sample and command is present and the plant reported it complete."""
        return not self.reason

    @property
    def times(self):
        """Sample times since the trial start (s)."""
        return np.arange(len(self.q_d)) * self.dt_ns / NS


@dataclass
class BagAnalysis:
    """All trials of a bag plus its metadata."""

    path: str
    trials: list
    custom_data: dict
    joint_names: list
    truncated: bool = False
    controller: str = ''          # the controller's executable (its recorded settings)
    limits: tuple = ()            # the effort limits the figures count saturation against

    def law(self):
        """Return the learning law and its parameters, from the recorded controller settings.

        Read back from the running controller; failing that, what it was started with (a law
        it was not given is its default, ``kuc``); ``'unknown'`` when the bag holds neither.
        """
        from ilc_ros.bag.trials import recorded_settings
        values, source = recorded_settings(self.custom_data, self.controller)
        if source is None:
            return {'law': 'unknown'}
        law = values.get('law', 'kuc')
        keys = {'kuc': ('beta', 'shift'),
                'norm_optimal': ('model_error', 'noilc_q_e', 'noilc_q_de', 'noilc_r'),
                'pd_q': ('pdq_kp', 'pdq_kd', 'shift', 'pdq_cutoff', 'pdq_order',
                         'model_error')}.get(law, ())
        return {'law': law, **{k: values[k] for k in keys if k in values}}

    def completed(self):
        """Trials the controller learned from (complete, with an iteration number)."""
        return [t for t in self.trials if t.complete and t.iteration is not None]

    def series(self, name):
        """Return a metric over the completed trials: ``(iterations (m,), values (m, n))``."""
        done = self.completed()
        return (np.array([t.iteration for t in done]),
                np.array([t.metrics[name] for t in done]).reshape(len(done), -1))

    def trial_series(self, name):
        """Return a metric over every trial: ``(trials (m,), values (m, n))``.

        The rows of a trial that did not complete (or was not learned from) are NaN.
        """
        n = len(self.joint_names)
        rows = [np.asarray(t.metrics[name], dtype=float).reshape(n)
                if t.complete and t.iteration is not None and name in t.metrics
                else np.full(n, np.nan) for t in self.trials]
        return np.array([t.index for t in self.trials]), np.array(rows).reshape(-1, n)

    def skipped(self):
        """``(trial, reason)`` of the trials that did not complete (or were not learned from)."""
        return [(t.index, t.reason or 'not learned from by the controller')
                for t in self.trials if not (t.complete and t.iteration is not None)]


def load_bag(path, system, limits, allow_truncated=False, commands='effort'):
    """Read a joint-space bag and rebuild every trial; :class:`BagError` on unusable input.

    Parameters
    ----------
    path : str
        The bag folder.
    system : SystemSpec
        The system that recorded it (its sample, command topics and node names).
    limits : callable
        ``limits(bag, names) -> (n,)`` effort limits (from the recorded settings), against
        which the figures count saturated samples.
    allow_truncated : bool
        Read a bag whose recorder was killed, up to its last complete chunk.
    commands : str
        ``effort`` (torque commands: the figures of the joint-space controller) or
        ``position`` (a position-controlled robot: the commands are the learned reference
        positions; the torque figures are NaN, ``rms_offset`` is the rms of r - q_d).

    The feedback torque is recomputed with the gains each trial ran with (from the
    controller's figures, else the recorded settings).
    """
    bag = load_trials(path, allow_truncated=allow_truncated, expect_system=system.name,
                      sample_topic=system.sample_topics)
    sample_topic = bag.sample_topic
    needed = [bag.topic(sample_topic), bag.topic(system.command_topic)]
    missing = [t for t in needed if t not in bag.reader.topics]
    if missing:
        raise BagError(f'{path} is not a {system.name} bag: topics {missing} are missing')
    names = bag.trials[0].names
    n = len(names)
    limits = tuple(float(x) for x in limits(bag, names))
    trials = []
    for tr in bag.trials:
        shape = (tr.n_samples, n)
        trials.append(TrialData(
            index=tr.index, start_ns=tr.start_ns, dt_ns=tr.dt_ns, q_d=tr.positions,
            dq_d=tr.velocities, q=np.full(shape, np.nan), dq=np.full(shape, np.nan),
            T=np.full(shape, np.nan), applied=np.full(shape, np.nan), status=tr.status,
            payload_mass=_number(tr.status_values.get('payload_mass'))))
    by_index = {t.index: t for t in trials}
    for tr, k, (q, dq) in bag.samples(sample_topic,
                                      joint_state_parser(names, ('position', 'velocity'))):
        by_index[tr.index].q[k] = q
        by_index[tr.index].dq[k] = dq
    for tr, k, (eff,) in bag.samples(sample_topic, joint_state_parser(names, ('effort',))):
        by_index[tr.index].applied[k] = eff
    if commands == 'position':
        for t in trials:
            t.r = np.full(t.q.shape, np.nan)
        for tr, k, (pos,) in bag.samples(system.command_topic,
                                         joint_state_parser(names, ('position',))):
            by_index[tr.index].r[k] = pos
    else:
        for tr, k, (eff,) in bag.samples(system.command_topic,
                                         joint_state_parser(names, ('effort',))):
            by_index[tr.index].T[k] = eff
    last_gains = _gains_of(bag.settings(system.node('controller').executable))
    for raw, tr in zip(bag.trials, trials):
        rep = raw.figures
        if rep is not None:
            tr.iteration = int(rep['iteration'])
            tr.reported = rep
            last_gains = _gains_of(rep) or last_gains
        tr.stop = raw.stop
        tr.gains = last_gains
        if tr.r is not None and not np.isnan(tr.q).all():
            e = tr.q_d - tr.q
            de = tr.dq_d - tr.dq
            nan = np.full(n, np.nan)
            tr.metrics = {'rms_e': np.sqrt(np.mean(e ** 2, axis=0)),
                          'rms_de': np.sqrt(np.mean(de ** 2, axis=0)),
                          'rms_offset': np.sqrt(np.nanmean((tr.r - tr.q_d) ** 2, axis=0)),
                          **{m: nan for m in METRIC_NAMES if m not in ('rms_e', 'rms_de')},
                          'e': e, 'de': de}
        elif tr.gains is not None and not np.isnan(tr.q).all():
            e = tr.q_d - tr.q
            de = tr.dq_d - tr.dq
            Te = tr.gains['K'] * e + tr.gains['L'] * de
            H = tr.T - Te
            tr.metrics = trial_metrics(e, de, H, Te, tr.T, limits)
            tr.metrics.update(e=e, de=de, H=H, Te=Te)
    return BagAnalysis(path=str(path), trials=trials, custom_data=bag.custom_data,
                       joint_names=names, truncated=getattr(bag.reader, 'truncated', False),
                       controller=system.node('controller').executable, limits=limits)


def _number(value):
    return float(value) if isinstance(value, (int, float)) and value is not None else np.nan


def _gains_of(values):
    try:
        return {'K': np.asarray(values['K'], dtype=float),
                'L': np.asarray(values['L'], dtype=float)}
    except (KeyError, TypeError, ValueError):
        return None


def format_table(analysis, wide=None):
    """Per-iteration table (text).

    ``wide`` (default: three joints or fewer) adds the sums of H^2 and T_e^2 and the saturated
    samples per joint; the narrow form keeps rms e, rms de and the peak |T| (the CSV has all).
    """
    names = analysis.joint_names
    n = len(names)
    wide = n <= 3 if wide is None else wide
    j = ' '.join
    if any(t.r is not None for t in analysis.trials):
        return _position_table(analysis)
    head = (f'{"trial":>5} {"iter":>4} {"load":>4} {"status":<9} '
            + j(f'{"rms_e" + str(i + 1):>9}' for i in range(n)) + ' '
            + j(f'{"rms_de" + str(i + 1):>9}' for i in range(n)) + ' '
            + (j(f'{"sumH2_" + str(i + 1):>9}' for i in range(n)) + ' '
               + j(f'{"sumTe2_" + str(i + 1):>9}' for i in range(n)) + ' ' if wide else '')
            + j(f'{"peakT" + str(i + 1):>7}' for i in range(n))
            + (' ' + j(f'{"sat" + str(i + 1):>5}' for i in range(n)) if wide else ''))
    lines = ['units: rms_e rad, rms_de rad/s, sums N^2 m^2 over samples 0..N, peak |T| N m, '
             'sat = samples over the torque limit' if wide else
             'units: rms_e rad, rms_de rad/s, peak |T| N m (all figures: table.csv)', head]
    for tr in analysis.trials:
        status = 'complete' if tr.complete else ('aborted' if tr.status.startswith('aborted')
                                                 else 'partial')
        it = '-' if tr.iteration is None else str(tr.iteration)
        load = '-' if np.isnan(tr.payload_mass) else f'{tr.payload_mass:g}'
        m = tr.metrics
        if not m or not tr.complete:
            why = tr.reason or 'not learned from by the controller'
            lines.append(f'{tr.index:>5} {it:>4} {load:>4} {status:<9} no figures: {why}')
            continue
        lines.append(f'{tr.index:>5} {it:>4} {load:>4} {status:<9} '
                     + j(f'{v:9.3e}' for v in m['rms_e']) + ' '
                     + j(f'{v:9.3e}' for v in m['rms_de']) + ' '
                     + (j(f'{v:9.3e}' for v in m['sum_H2']) + ' '
                        + j(f'{v:9.3e}' for v in m['sum_Te2']) + ' ' if wide else '')
                     + j(f'{v:7.2f}' for v in m['peak_torque'])
                     + (' ' + j(f'{int(v):5d}' for v in m['saturated_samples'])
                        if wide else ''))
    return '\n'.join(lines)


def _position_table(analysis):
    """Return the table of a position-controlled robot: rms e and de, the reference offset."""
    n = len(analysis.joint_names)
    j = ' '.join
    lines = ['units: rms_e, rms_off (r - q_d) rad, rms_de rad/s',
             f'{"trial":>5} {"iter":>4} {"status":<9} '
             + j(f'{"rms_e" + str(i + 1):>9}' for i in range(n)) + ' '
             + j(f'{"rms_de" + str(i + 1):>9}' for i in range(n)) + ' '
             + j(f'{"rms_off" + str(i + 1):>9}' for i in range(n))]
    for tr in analysis.trials:
        it = '-' if tr.iteration is None else str(tr.iteration)
        m = tr.metrics
        if not m or not tr.complete:
            why = tr.reason or 'not learned from by the controller'
            lines.append(f'{tr.index:>5} {it:>4} {"partial":<9} no figures: {why}')
            continue
        lines.append(f'{tr.index:>5} {it:>4} {"complete":<9} '
                     + j(f'{v:9.3e}' for v in m['rms_e']) + ' '
                     + j(f'{v:9.3e}' for v in m['rms_de']) + ' '
                     + j(f'{v:9.3e}' for v in m['rms_offset']))
    return '\n'.join(lines)


def write_csv(analysis, path):
    """One row per trial, one column per metric and joint.

    A trial that did not complete has ``completed`` false, its ``reason``, and empty figures.
    """
    import csv
    cols = ['trial', 'iteration', 'payload_mass', 'status', 'completed', 'reason']
    n = len(analysis.joint_names)
    cols += [f'{m}_{i + 1}' for m in METRIC_NAMES for i in range(n)]
    with open(path, 'w', encoding='utf-8', newline='') as f:
        writer = csv.writer(f)
        writer.writerow(cols)
        for tr in analysis.trials:
            row = [str(tr.index), '' if tr.iteration is None else str(tr.iteration),
                   f'{tr.payload_mass:g}', 'complete' if tr.complete else 'incomplete',
                   'true' if tr.complete else 'false', tr.reason]
            for m in METRIC_NAMES:
                vals = tr.metrics.get(m) if tr.complete else None
                row += [repr(float(v)) for v in vals] if vals is not None else [''] * n
            writer.writerow(row)
