"""Analyse a spacearm bag: per-trial table, the issue's claims as measured, CSV and a figure.

From the bag: the reference (ilc/reference), the samples (joint_states with base/imu: arm and
wheel positions and rates, the applied torque, the base attitude), the commands
(joint_commands), the base's ground truth (base/odom), the plant's verdicts
(ilc/trial_status: saturated and speed-limited samples, momentum drift), the controller's
figures and stop reports (ilc/metrics: the estimates' figures, the model torque error, V per
sample) and the recorded settings (the controller, its gains; the plant's true system).

The tracking figures (rms arm and attitude errors, peak wheel speed and torques) are
recomputed from the recorded samples with the controller's own function
(:func:`~ilc_ros.systems.spacearm.core.session.tracking_figures`) and compared with what the
controller reported. Kuc's sufficient conditions (``ilc``) are evaluated here, with the true
system of the recorded plant settings (they take a few seconds; the node does not spend them
between two samples). One bag is one controller; ``python -m
ilc_ros.systems.spacearm.compare`` sets three bags side by side. ``ilc_analyze BAG`` runs it.
"""

from dataclasses import dataclass, field
import os

import numpy as np

from ilc_ros.bag.trials import (finite, incomplete_reason, joint_state_parser, load_trials,
                                skipped_line, stamp_ns)
from ilc_ros.core.errors import BagError, IlcError
from ilc_ros.core.trajectory import Reference
from ilc_ros.systems.spacearm import SYSTEM
from ilc_ros.systems.spacearm.core.metrics import attitude_angles
from ilc_ros.systems.spacearm.core.session import tracking_figures, TrialSignals

NS = 1_000_000_000
ATTITUDE = ('base_yaw', 'base_pitch', 'base_roll')
TRACKING = ('rms_arm_error_total', 'max_arm_error', 'rms_attitude_error', 'max_attitude_error',
            'peak_wheel_speed', 'peak_arm_torque', 'peak_wheel_torque', 'limited_samples')


@dataclass
class TrialData:
    """One trial as recovered from a bag (rows: samples 0..N; NaN where a message is missing)."""

    index: int                     # 1-based order in the bag (the plant's trial number)
    start_ns: int
    dt_ns: int
    reference: Reference           # desired (yaw, pitch, roll, arm...) as the plant sent it
    signals: TrialSignals          # what the controller saw and answered
    base_position: np.ndarray      # (N + 1, 3) m, world (base/odom)
    status: str = 'unknown'        # the plant's verdict
    status_values: dict = field(default_factory=dict)
    iteration: int = None          # the controller's iteration, if it learned from the trial
    reported: dict = None          # the controller's figures (ilc/metrics)
    stop: dict = None              # the controller's stop report, if it stopped the trial
    tracking: dict = field(default_factory=dict)   # recomputed from the bag's samples

    @property
    def whole(self):
        """Whether every sample and every command of the trial is in the bag."""
        s = self.signals
        return not (np.isnan(s.arm_q).any() or np.isnan(s.quaternion).any()
                    or np.isnan(s.commanded).any())

    @property
    def reason(self):
        """Why the trial did not complete (``''`` if it did): a stop, an abort, missing data."""
        s = self.signals
        missing = int(np.sum(np.isnan(s.arm_q).any(axis=1) | np.isnan(s.quaternion).any(axis=1)
                             | np.isnan(s.commanded).any(axis=1)))
        return incomplete_reason(self.status, self.stop, missing, len(s.arm_q))

    @property
    def learned(self):
        """Whether the controller learned from it (complete, figures reported)."""
        return self.reported is not None and self.status == 'complete'

    @property
    def times(self):
        """Sample times since the trial start (s)."""
        return np.arange(self.reference.n_samples) * self.dt_ns / NS

    @property
    def verdict(self):
        """``complete``, ``stopped``, ``aborted`` or ``partial``."""
        if self.stop is not None:
            return 'stopped'
        if self.status.startswith('aborted'):
            return 'aborted'
        return 'complete' if self.status == 'complete' and self.whole else 'partial'


@dataclass
class SpaceArmBag:
    """All trials of a bag and the run's settings."""

    path: str
    trials: list
    custom_data: dict
    controller: str
    plant_settings: dict
    controller_settings: dict
    joint_names: list
    truncated: bool = False

    def learned(self):
        """Trials the controller learned from, in order."""
        return [t for t in self.trials if t.learned]

    def skipped(self):
        """``(trial, reason)`` of the trials that did not complete (no figures)."""
        return [(t.index, t.reason) for t in self.trials if t.reason]

    def trial_series(self, name, source='tracking'):
        """Return ``(trials (m,), values (m,))`` of a scalar figure over every trial.

        The value of a trial that did not complete (or was not learned from) is NaN.
        """
        values = [float(np.asarray(getattr(t, source)[name], dtype=float).reshape(-1)[0])
                  if t.learned and name in getattr(t, source) else float('nan')
                  for t in self.trials]
        return np.array([t.index for t in self.trials], dtype=int), np.array(values)

    def series(self, name, source='reported'):
        """Return ``(iterations (m,), values (m, ...))`` of a figure over the learned trials.

        ``source`` is ``reported`` (the controller's figures) or ``tracking`` (from the bag).
        """
        done = [t for t in self.learned() if name in getattr(t, source)]
        return (np.array([t.iteration for t in done], dtype=int),
                np.array([np.asarray(getattr(t, source)[name], dtype=float) for t in done]))


def _imu(msg):
    o, w = msg.orientation, msg.angular_velocity
    quat, rate = [o.x, o.y, o.z, o.w], [w.x, w.y, w.z]
    if not (finite(quat) and finite(rate)) or abs(np.linalg.norm(quat) - 1.0) > 1e-6:
        return None
    return stamp_ns(msg.header.stamp), (np.asarray(quat, dtype=float),
                                        np.asarray(rate, dtype=float))


def _odom(msg):
    p = msg.pose.pose.position
    pos = [p.x, p.y, p.z]
    if not finite(pos):
        return None
    return stamp_ns(msg.header.stamp), np.asarray(pos, dtype=float)


def load_bag(path, allow_truncated=False):
    """Read a spacearm bag and rebuild every trial; raises :class:`BagError` if unusable."""
    bag = load_trials(path, allow_truncated=allow_truncated, expect_system=SYSTEM.name,
                      sample_topic=SYSTEM.sample_topic)
    needed = [bag.topic(t) for t in (SYSTEM.sample_topic, 'base/imu', SYSTEM.command_topic)]
    missing = [t for t in needed if t not in bag.reader.topics]
    if missing:
        raise BagError(f'{path} is not a {SYSTEM.name} bag: topics {missing} are missing')
    plant = bag.settings(SYSTEM.node('plant').executable)
    ctrl = bag.settings(SYSTEM.node('controller').executable)
    channels = list(bag.trials[0].names)
    arm = [c for c in channels if c not in ATTITUDE]
    order = [channels.index(c) for c in ATTITUDE] + [channels.index(c) for c in arm]
    n = len(arm)
    names = arm + ['wheel_x', 'wheel_y', 'wheel_z']
    trials = []
    for tr in bag.trials:
        q, dq = tr.positions[:, order], tr.velocities[:, order]
        ref = Reference(dt=tr.dt_ns / NS, q=q, dq=dq, ddq=np.zeros_like(q))
        trials.append(TrialData(
            index=tr.index, start_ns=tr.start_ns, dt_ns=tr.dt_ns, reference=ref,
            signals=TrialSignals(tr.n_samples, n), base_position=np.full((tr.n_samples, 3),
                                                                         np.nan),
            status=tr.status, status_values=tr.status_values, iteration=tr.iteration,
            reported=tr.figures, stop=tr.stop))
    by_index = {t.index: t for t in trials}
    for tr, k, (pos, vel, eff) in bag.samples(
            SYSTEM.sample_topic, joint_state_parser(names, ('position', 'velocity', 'effort'))):
        s = by_index[tr.index].signals
        s.arm_q[k], s.wheel_rate[k], s.reported[k] = pos[:n], vel[n:], eff
    for tr, k, (quat, _) in bag.samples('base/imu', _imu):
        by_index[tr.index].signals.quaternion[k] = quat
    for tr, k, (eff,) in bag.samples(SYSTEM.command_topic, joint_state_parser(names, ('effort',))):
        by_index[tr.index].signals.commanded[k] = eff
    for tr, k, pos in bag.samples('base/odom', _odom):
        by_index[tr.index].base_position[k] = pos
    for t in trials:
        if not t.reason:        # a stopped, aborted or cut-short trial has no figures
            t.tracking = tracking_figures(t.signals, t.reference)
    kind = str(ctrl.get('controller') or next(
        (t.reported.get('controller') for t in trials if t.reported), 'unknown'))
    return SpaceArmBag(path=str(path), trials=trials, custom_data=bag.custom_data,
                       controller=kind, plant_settings=plant, controller_settings=ctrl,
                       joint_names=names, truncated=getattr(bag.reader, 'truncated', False))


def _fmt(value, spec):
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return '-'
    return format(value, spec)


def format_table(data):
    """Per-trial table (text): tracking from the bag, estimates' figures from the controller."""
    model_based = data.controller in ('adaptive', 'computed_torque')
    head = (f'{"trial":>5} {"iter":>4} {"status":<8} {"rms_arm":>9} {"max_arm":>9} '
            f'{"rms_att":>9} {"max_att":>9} {"wheel":>6} {"tau_arm":>7} {"tau_whl":>7} '
            f'{"sat":>4} {"spd":>4}')
    head += (f' {"mte":>7} {"th_err":>6} {"excess":>7} {"bnd":>3} {"V_rise":>8}' if model_based
             else f' {"sumH2":>9} {"sumTe2":>9}')
    lines = [f'{data.controller} ({os.path.basename(data.path.rstrip(os.sep))}); units: rms/max '
             'arm error rad, attitude error rad (rotation angle), wheel = peak wheel speed '
             'rad/s, tau = peak applied torque N m, sat/spd = samples torque- or '
             'speed-limited (plant), mte = ||Y_d (theta_hat - theta)|| / ||Y_d theta||, '
             'th_err = ||theta_hat - theta|| / ||theta||, excess = largest estimate distance '
             'from nominal in group scales, V_rise = largest one-sample rise of V / V_max',
             head]
    for t in data.trials:
        it = '-' if t.iteration is None else str(t.iteration)
        m, r = t.tracking, t.reported or {}
        sv = t.status_values
        if not m:
            lines.append(f'{t.index:>5} {it:>4} {t.verdict:<8} no figures: {t.reason}')
            continue
        line = (f'{t.index:>5} {it:>4} {t.verdict:<8} {m["rms_arm_error_total"]:9.3e} '
                f'{m["max_arm_error"]:9.3e} {m["rms_attitude_error"]:9.3e} '
                f'{m["max_attitude_error"]:9.3e} {np.max(m["peak_wheel_speed"]):6.1f} '
                f'{np.max(m["peak_arm_torque"]):7.2f} {np.max(m["peak_wheel_torque"]):7.2f} '
                f'{_fmt(sv.get("saturated_samples"), "4d")} '
                f'{_fmt(sv.get("speed_limited_samples"), "4d")}')
        if model_based:
            bounded = r.get('bounded')
            line += (f' {_fmt(r.get("model_torque_error"), "7.4f")} '
                     f'{_fmt(r.get("theta_error"), "6.3f")} {_fmt(r.get("theta_excess"), "7.3f")}'
                     f' {"-" if bounded is None else ("yes" if bounded else "NO"):>3} '
                     f'{_fmt(r.get("V_rise_ratio"), "8.1e")}')
        else:
            h2, te2 = r.get('sum_H2'), r.get('sum_Te2')
            line += (f' {_fmt(None if h2 is None else float(np.sum(h2)), "9.3e")} '
                     f'{_fmt(None if te2 is None else float(np.sum(te2)), "9.3e")}')
        lines.append(line)
    return '\n'.join(lines)


def write_csv(data, path):
    """One row per trial: tracking (from the bag), plant counts, the controller's figures."""
    n = len(data.joint_names) - 3
    per_joint = [('rms_arm_error', n), ('peak_wheel_speed', 3), ('peak_arm_torque', n),
                 ('peak_wheel_torque', 3)]
    scalars = ['rms_arm_error_total', 'max_arm_error', 'rms_attitude_error',
               'max_attitude_error', 'limited_samples']
    plant = ['saturated_samples', 'speed_limited_samples', 'linear_momentum_drift',
             'angular_momentum_drift']
    reported = ['model_torque_error', 'theta_error', 'theta_excess', 'theta_change',
                'bounded', 'V_start', 'V_end', 'V_max', 'V_rise_ratio', 'rms_s']
    cols = ['trial', 'iteration', 'controller', 'status', 'completed', 'reason'] + scalars \
        + [f'{name}_{i + 1}' for name, size in per_joint for i in range(size)] + plant + reported

    def text(v):
        if v is None:
            return ''
        if isinstance(v, bool):
            return str(int(v))
        return repr(float(v)) if isinstance(v, (int, float)) else str(v)

    import csv
    with open(path, 'w', encoding='utf-8', newline='') as f:
        writer = csv.writer(f)
        writer.writerow(cols)
        for t in data.trials:
            # A trial that did not complete: completed false, its reason, no figures.
            done = not t.reason
            m, r = t.tracking, (t.reported or {}) if done else {}
            row = [str(t.index), '' if t.iteration is None else str(t.iteration),
                   data.controller, t.verdict, 'true' if done else 'false', t.reason]
            row += [text(m.get(s)) for s in scalars]
            for name, size in per_joint:
                vals = m.get(name)
                row += [text(v) for v in vals] if vals is not None else [''] * size
            row += [text(t.status_values.get(s) if done else None) for s in plant]
            row += [text(r.get(s)) for s in reported]
            writer.writerow(row)


def _kuc_condition(data):
    """Kuc's sufficient conditions on the true plant (None if the settings are missing)."""
    from ilc_ros.systems.spacearm.core.convergence import check_ilc_conditions
    from ilc_ros.systems.spacearm.core.reduced import parameters_of, SpaceArmControlModel
    from ilc_ros.systems.spacearm.core.session import ilc_gains, true_system
    try:
        truth = true_system(data.plant_settings)
        gains = ilc_gains(data.controller_settings)
    except (KeyError, TypeError, ValueError, IlcError):
        return None
    model = SpaceArmControlModel(truth)
    ref = data.trials[0].reference
    return check_ilc_conditions(model, parameters_of(truth, model.layout), ref, gains)


def claims(data):
    """Measure the issue's expected shape on this bag (one controller); returns a dict.

    Every controller: rms arm and attitude errors of the first, best and last learned trials,
    the share of trials that improved on the one before, peak wheel speed and torque against
    the limits, the momentum drift, stopped trials, and how closely the bag reproduces the
    controller's own tracking figures. ``adaptive``/``computed_torque``: the model torque
    error and the parameter error at the first and last trials, the largest estimate excess and
    whether every learned trial stayed bounded, V's largest one-sample rise (relative to its
    maximum) and its total rise against its total fall. ``ilc``: Kuc's conditions on the true
    plant and whether the error drifts up after its best trial.
    """
    done = data.learned()
    if not done:
        return {}
    out = {'controller': data.controller, 'trials': len(data.trials), 'learned': len(done),
           'stopped': sum(t.stop is not None for t in data.trials),
           'aborted': sum(t.verdict == 'aborted' for t in data.trials),
           'skipped': data.skipped()}
    first_stop = next((t.stop for t in data.trials if t.stop is not None), None)
    if first_stop is not None:
        out['first_stop'] = first_stop.get('reason', first_stop.get('message'))
    it, e = data.series('rms_arm_error_total', 'tracking')
    _, att = data.series('rms_attitude_error', 'tracking')
    if not len(it):
        return out
    best = int(np.argmin(e))
    out.update(first_iteration=int(it[0]), last_iteration=int(it[-1]),
               rms_arm_first=float(e[0]), rms_arm_last=float(e[-1]),
               rms_arm_best=float(e[best]), best_iteration=int(it[best]),
               ratio_last_first=float(e[-1] / e[0]), rms_att_first=float(att[0]),
               rms_att_last=float(att[-1]),
               improved_share=float(np.mean(np.diff(e) < 0)) if len(e) > 1 else float('nan'))
    tracked = [t for t in done if t.tracking]      # learned, and whole in the bag
    wheel = max(float(np.max(t.tracking['peak_wheel_speed'])) for t in tracked)
    tau_w = max(float(np.max(t.tracking['peak_wheel_torque'])) for t in tracked)
    tau_a = max(float(np.max(t.tracking['peak_arm_torque'])) for t in tracked)
    ps = data.plant_settings
    out.update(peak_wheel_speed=wheel, wheel_speed_limit=ps.get('wheel_speed_limit'),
               peak_wheel_torque=tau_w, wheel_torque_limit=ps.get('wheel_torque_limit'),
               peak_arm_torque=tau_a, arm_torque_limit=ps.get('arm_torque_limit'))
    sat = [t.status_values.get('saturated_samples') for t in data.trials if not t.reason]
    sat = [v for v in sat if isinstance(v, int)]
    if sat:
        out['saturated_trials'] = sum(v > 0 for v in sat)
        out['saturated_samples_max'] = max(sat)
    drifts = [t.status_values.get('angular_momentum_drift') for t in data.trials
              if not t.reason]
    drifts = [d for d in drifts if isinstance(d, (int, float))]
    if drifts:
        out['angular_momentum_drift_max'] = float(max(drifts))
    diffs = []
    for t in tracked:
        for key in TRACKING:
            a = np.asarray(t.tracking[key], dtype=float)
            b = np.asarray(t.reported.get(key, np.nan), dtype=float)
            if a.shape == b.shape:
                diffs.append(float(np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-300))))
    out['bag_vs_controller_rel'] = max(diffs) if diffs else float('nan')
    if data.controller in ('adaptive', 'computed_torque'):
        out.update(_model_claims(data, done))
    elif data.controller == 'ilc':
        report = _kuc_condition(data)
        if report is not None:
            out['kuc'] = report.as_dict()
            out['kuc_summary'] = report.summary()
        out['drifts_up'] = bool(e[-1] > 1.5 * e[best] and best < len(e) - 1)
    return out


def _model_claims(data, done):
    out = {}
    for key in ('model_torque_error', 'theta_error'):
        it, v = data.series(key)
        if len(it):
            out[f'{key}_first'], out[f'{key}_last'] = float(v[0]), float(v[-1])
    _, excess = data.series('theta_excess')
    if len(excess):
        out['theta_excess_max'] = float(np.max(excess))
    bounded = [t.reported.get('bounded') for t in done]
    out['bounded_all'] = bool(all(b is True for b in bounded))
    _, change = data.series('theta_change')
    if len(change) > 1:
        out['theta_change_first'], out['theta_change_last'] = float(change[0]), float(change[-1])
    rises, falls, ratios = [], [], []
    for t in done:
        V = t.reported.get('V')
        if isinstance(V, list) and len(V) > 1 and finite(V):
            dV = np.diff(np.asarray(V, dtype=float))
            rises.append(float(dV[dV > 0].sum()))
            falls.append(float(-dV[dV < 0].sum()))
            ratios.append(float(max(dV.max(), 0.0) / max(np.max(V), 1e-300)))
    if ratios:
        out['V_rise_ratio_max'] = max(ratios)
        out['V_rise_over_fall'] = float(np.sum(rises) / max(np.sum(falls), 1e-300))
        out['V_trials'] = len(ratios)
    return out


def format_claims(c):
    """Format the measured claims (text)."""
    if not c:
        return ''
    lines = [f'{c["controller"]}: {c["learned"]} of {c["trials"]} trials learned from'
             + (f', {c["stopped"]} stopped (first: {c.get("first_stop")})' if c['stopped']
                else '') + (f', {c["aborted"]} aborted' if c['aborted'] else '')]
    skipped = skipped_line(c.get('skipped') or [])
    if skipped:
        lines.append(skipped)
    if 'rms_arm_first' not in c:
        return '\n'.join(lines)
    lines.append(
        f'rms arm error: iteration {c["first_iteration"]} {c["rms_arm_first"]:.3e} rad -> '
        f'iteration {c["last_iteration"]} {c["rms_arm_last"]:.3e} rad '
        f'(x{c["ratio_last_first"]:.3g}; best {c["rms_arm_best"]:.3e} at iteration '
        f'{c["best_iteration"]}; '
        f'{100 * c["improved_share"]:.0f}% of trials improved on the one before); attitude '
        f'{c["rms_att_first"]:.3e} -> {c["rms_att_last"]:.3e} rad')
    lines.append(
        f'peaks: wheel speed {c["peak_wheel_speed"]:.1f} rad/s (limit '
        f'{c["wheel_speed_limit"]}), wheel torque {c["peak_wheel_torque"]:.2f} N m (limit '
        f'{c["wheel_torque_limit"]}), arm torque {c["peak_arm_torque"]:.2f} N m (limit '
        f'{c["arm_torque_limit"]})'
        + (f'; angular momentum drift <= {c["angular_momentum_drift_max"]:.2e} N m s'
           if 'angular_momentum_drift_max' in c else ''))
    if 'saturated_trials' in c:
        lines.append(f'torque limits acted (plant) in {c["saturated_trials"]} of {c["trials"]} '
                     f'trials, on up to {c["saturated_samples_max"]} samples of a trial')
    lines.append("the bag reproduces the controller's tracking figures to a relative "
                 f'{c["bag_vs_controller_rel"]:.1e}')
    if 'model_torque_error_first' in c:
        lines.append(
            f'model torque error ||Y_d (theta_hat - theta)|| / ||Y_d theta||: '
            f'{c["model_torque_error_first"]:.4f} -> {c["model_torque_error_last"]:.4f}; '
            f'parameter error {c.get("theta_error_first", float("nan")):.3f} -> '
            f'{c.get("theta_error_last", float("nan")):.3f} (estimates '
            + ('do not converge to the truth' if c.get('theta_error_last', 0) > 0.05
               else 'approach the truth') + ')')
    if 'bounded_all' in c:
        line = (f'estimates bounded in every learned trial: {"yes" if c["bounded_all"] else "NO"}'
                f' (largest excess {c.get("theta_excess_max", float("nan")):.3g} group scales '
                'from nominal')
        if 'theta_change_first' in c:
            line += (f'; change per trial {c["theta_change_first"]:.3g} -> '
                     f'{c["theta_change_last"]:.3g}')
        lines.append(line + ')')
    if 'V_rise_ratio_max' in c:
        lines.append(
            f'Lyapunov function V over {c["V_trials"]} trials: largest one-sample rise '
            f'{c["V_rise_ratio_max"]:.2e} of V_max, total rise / total fall '
            f'{c["V_rise_over_fall"]:.2e}'
            + (' (computed torque: V = 1/2 s^T M s of a wrong model, no Lyapunov function)'
               if c['controller'] == 'computed_torque' else
               ' (in continuous time dV/dt = -s^T K_D s <= 0; rises are discretization)'))
    if 'kuc_summary' in c:
        lines.append(f"Kuc's sufficient conditions on the true plant: {c['kuc_summary']}")
    if 'drifts_up' in c:
        lines.append('ILC error after its best trial: '
                     + ('drifts up (last > 1.5 x best)' if c['drifts_up'] else 'no drift'))
    return '\n'.join(lines)


def plot(data, path, title=None):
    """Draw the run into one PNG: errors per trial, tracking, wheel speeds, V over a trial."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    done = data.learned()
    if not done:
        raise BagError(f'{data.path}: no learned trial to plot')
    first, last = done[0], done[-1]
    colors = plt.get_cmap('tab10').colors
    fig, axes = plt.subplots(2, 3, figsize=(16, 9), constrained_layout=True)
    ax = axes[0, 0]
    # Per trial: one that did not complete is a gap in the lines and a red line, not a value.
    it, e = data.trial_series('rms_arm_error_total')
    _, att = data.trial_series('rms_attitude_error')
    ax.semilogy(it, e, 'o-', ms=3, color=colors[0], label='rms arm error (rad)')
    ax.semilogy(it, att, 's-', ms=3, color=colors[1], label='rms base attitude error (rad)')
    stopped = [i for i, _ in data.skipped()]
    for x in stopped:
        ax.axvline(x, color='red', lw=0.8, alpha=0.5)
    note = f' (red: {len(stopped)} not completed, no figures)' if stopped else ''
    ax.set_title('tracking error per trial' + note, fontsize=10)
    ax.set_xlabel('trial')
    ax.grid(alpha=0.3, which='both')
    ax.legend(fontsize=8)
    n = len(data.joint_names) - 3
    ax = axes[0, 1]
    for tr, ls in ((first, ':'), (last, '-')):
        err = np.degrees(tr.signals.arm_q - tr.reference.q[:, 3:])
        for j in range(n):
            ax.plot(tr.times, err[:, j], ls=ls, lw=1.0, color=colors[j % 10],
                    label=f'{data.joint_names[j]}, it {tr.iteration}')
    ax.set_title(f'arm tracking error q - q_d: iteration {first.iteration} (dotted) and '
                 f'{last.iteration}', fontsize=10)
    ax.set_xlabel('t (s)')
    ax.set_ylabel('deg')
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    ax = axes[0, 2]
    for tr, ls in ((first, ':'), (last, '-')):
        ax.plot(tr.times, np.degrees(attitude_angles(tr.signals.quaternion)), ls=ls,
                color=colors[3], label=f'iteration {tr.iteration}')
    ax.set_title('base attitude error (rotation angle from the initial attitude)', fontsize=10)
    ax.set_xlabel('t (s)')
    ax.set_ylabel('deg')
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax = axes[1, 0]
    for w in range(3):
        ax.plot(last.times, last.signals.wheel_rate[:, w], color=colors[w],
                label=data.joint_names[n + w])
    limit = data.plant_settings.get('wheel_speed_limit')
    if isinstance(limit, (int, float)):
        peak = float(np.nanmax(np.abs(last.signals.wheel_rate)))
        if peak > 0.5 * limit:
            for s in (-1, 1):
                ax.axhline(s * limit, color='grey', ls='--', lw=1)
        ax.set_title(f'wheel speeds, iteration {last.iteration} (limit {limit:g} rad/s)',
                     fontsize=10)
    ax.set_xlabel('t (s)')
    ax.set_ylabel('rad/s (relative to the base)')
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax = axes[1, 1]
    if data.controller == 'ilc':
        it, h2 = data.series('sum_H2')
        _, te2 = data.series('sum_Te2')
        if len(it):
            ax.semilogy(it, np.where(h2.sum(axis=1) > 0, h2.sum(axis=1), np.nan), 'o-', ms=3,
                        label='sum H^2 (learned feedforward)')
            ax.semilogy(it, te2.sum(axis=1), 's--', ms=3, label='sum T_e^2 (feedback)')
        ax.set_title('ILC: role exchange (N^2 m^2, all channels)', fontsize=10)
    else:
        for key, label, mk in (('model_torque_error', '||Y_d theta~|| / ||Y_d theta||', 'o-'),
                               ('theta_error', '||theta~|| / ||theta||', 's--')):
            it, v = data.series(key)
            if len(it):
                ax.semilogy(it, v, mk, ms=3, label=label)
        ax.set_title('model torque error and parameter error per trial', fontsize=10)
    ax.set_xlabel('iteration')
    ax.grid(alpha=0.3, which='both')
    ax.legend(fontsize=8)
    ax = axes[1, 2]
    drawn = False
    for tr, ls in ((first, ':'), (last, '-')):
        V = (tr.reported or {}).get('V')
        if isinstance(V, list) and finite(V):
            ax.semilogy(tr.times[:len(V)], np.maximum(np.asarray(V, float), 1e-300), ls=ls,
                        color=colors[4], label=f'iteration {tr.iteration}')
            drawn = True
    if drawn:
        ax.set_title('V = 1/2 s^T M s + 1/2 theta~^T Gamma^-1 theta~ (J) over a trial',
                     fontsize=10)
        ax.set_xlabel('t (s)')
        ax.legend(fontsize=8)
    else:
        it, peaks = data.series('peak_wheel_torque', 'tracking')
        for w in range(peaks.shape[1] if peaks.ndim == 2 else 0):
            ax.plot(it, peaks[:, w], marker='.', color=colors[w], label=data.joint_names[n + w])
        limit = data.plant_settings.get('wheel_torque_limit')
        if isinstance(limit, (int, float)):
            ax.axhline(limit, color='grey', ls='--', lw=1, label='limit')
        ax.legend(fontsize=8)
        ax.set_title('peak wheel torques per trial (N m); no V for this controller',
                     fontsize=10)
        ax.set_xlabel('iteration')
    ax.grid(alpha=0.3, which='both')
    for ax in (axes[0, 0], axes[1, 1]) + (() if drawn else (axes[1, 2],)):
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    fig.suptitle(title or f'space manipulator, {data.controller} '
                 f'({os.path.basename(data.path.rstrip(os.sep))})', fontsize=13)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


# The analysis interface every system offers (see ilc_ros.systems.base.SystemSpec.analysis).
load = load_bag
table = format_table
figure = plot
