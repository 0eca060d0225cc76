"""Analyse an arm bag: per-trial table, the learning as measured, a figure; from the bag alone.

The trials come from :func:`ilc_ros.bag.joint_space.load_bag` (reference, samples, commands,
verdicts, the gains each trial ran with). The robot is rebuilt from what the bag recorded:
the URDF on ``robot_description`` with the plant's recorded settings (joints, locked
positions, armature, effort limits), so the effort limits and the model are the run's own.

The claims, as measured: how far each law brought the rms errors down (last learned trial
against the first, per joint), the first trial below 5 % and 1 % of the first, and whether the
recorded effort is the torque that acted (``joint_states.effort`` at sample k + 1 equals the
command of sample k clipped to the effort limits: what a user re-simulating the bag relies
on).
"""

import os

import numpy as np

from ilc_ros.bag import joint_space
from ilc_ros.bag.trials import skipped_line
from ilc_ros.core.errors import BagError, IlcConfigError
from ilc_ros.systems.arm import SYSTEM

PLANT = SYSTEM.node('plant').executable
CONTROLLER = SYSTEM.node('controller').executable


def _robot_settings(bag):
    """Return the settings that named the robot (the controller's, if it framed the trials)."""
    ctrl = bag.settings(CONTROLLER)
    if ctrl.get('interface', 'trial') != 'trial' or not bag.settings(PLANT):
        return ctrl
    return bag.settings(PLANT)


def robot_of(bag):
    """Rebuild the run's robot from the bag: the plant's recorded settings, else its URDF.

    The settings name the robot (bundled, a file, or the URDF text); where that is not
    available here (a file of another machine, the extra not installed), the URDF recorded on
    ``robot_description`` is loaded with the recorded joints. Either way the model must have
    the digest the plant reported (``robot_digest`` in its trial statuses).
    """
    from ilc_ros.core.models.robot import load_arm, ROBOTS
    from ilc_ros.systems.arm.core.setup import robot_from
    settings = dict(_robot_settings(bag))
    digests = {t.status_values.get('robot_digest') for t in bag.trials} - {None}
    try:
        arm = robot_from(settings)
    except IlcConfigError as first:
        text = None
        topic = bag.topic('robot_description')
        if topic in bag.reader.topics:
            for _, _, _, msg in bag.reader.messages([topic]):
                text = msg.data
                break
        if not text:
            raise BagError(f'{bag.path}: the recorded robot cannot be rebuilt ({first}) and '
                           'the bag has no robot_description') from None
        entry = ROBOTS.get(settings.get('robot')) if not (
            settings.get('urdf_path') or settings.get('robot_description')) else None
        joints = list(settings.get('joints') or []) or (entry.joints if entry else None)
        locked = list(settings.get('locked_positions') or []) or (
            dict(entry.locked) if entry else None)
        try:
            arm = load_arm(urdf=text, joints=joints, locked_positions=locked,
                           armature=list(settings.get('armature') or []) or (
                               None if entry is None or entry.armature is None else None),
                           effort_limits=list(settings.get('effort_limits') or []) or None)
        except IlcConfigError as exc:
            raise BagError(f'{bag.path}: the recorded robot cannot be rebuilt: {exc}') from None
    if digests and arm.digest not in digests:
        raise BagError(f'{bag.path}: the robot rebuilt here (digest {arm.digest[:12]}) is not '
                       f'the one the run simulated ({sorted(d[:12] for d in digests)})')
    return arm


def load_bag(path, allow_truncated=False):
    """Read an arm bag (trials and the robot); raises :class:`BagError` on unusable input."""
    holder = {}

    def limits(bag, names):
        arm = robot_of(bag)
        holder['arm'] = arm
        holder['settings'] = _robot_settings(bag)
        holder['interface'] = bag.settings(CONTROLLER).get('interface', 'trial')
        if list(arm.joint_names) != list(names):
            raise BagError(f'{path}: the recorded robot has joints {list(arm.joint_names)}, '
                           f'the reference {list(names)}')
        return arm.effort_limits
    from ilc_ros.bag.reader import open_bag
    from ilc_ros.bag.trials import recorded_settings
    ctrl = recorded_settings(open_bag(path, allow_truncated=allow_truncated).custom_data,
                             CONTROLLER)[0]
    commands = 'position' if ctrl.get('interface') == 'jtc' else 'effort'
    analysis = joint_space.load_bag(path, SYSTEM, limits, allow_truncated, commands=commands)
    analysis.arm = holder['arm']
    analysis.plant_settings = holder['settings']
    analysis.interface = holder['interface']
    return analysis


def format_table(analysis):
    """Per-trial table (text), with the robot and the engine first."""
    s = analysis.plant_settings
    where = (f'engine {s.get("engine", "?")}' if analysis.interface == 'trial' else
             f'an external robot ({analysis.interface} interface)')
    head = (f'robot {analysis.arm.name} ({analysis.arm.source}), joints '
            f'{", ".join(analysis.joint_names)}; {where}; trajectory '
            f'{s.get("trajectory", "?")}')
    return head + '\n' + joint_space.format_table(analysis)


write_csv = joint_space.write_csv


def effort_consistency(analysis):
    """Return the largest ``|effort(k + 1) - clip(command(k))|`` over the complete trials (N m).

    NaN when no complete trial has both. 0 (to rounding) means the recorded effort is exactly
    the torque that acted over each sample.
    """
    limits = np.asarray(analysis.limits, dtype=float)
    worst = np.nan
    for tr in analysis.trials:
        if not tr.complete:
            continue
        applied = np.clip(tr.T[:-1], -limits, limits)
        recorded = tr.applied[1:]
        gap = np.nanmax(np.abs(recorded - applied)) if np.isfinite(recorded).any() else np.nan
        worst = gap if np.isnan(worst) else max(worst, gap)
    return float(worst)


def claims(analysis):
    """Return the learning as measured (a dict of numbers and lists)."""
    out = {'law': analysis.law(), 'skipped': analysis.skipped(), 'robot': analysis.arm.name,
           'engine': (analysis.plant_settings.get('engine') if analysis.interface == 'trial'
                      else f'external robot ({analysis.interface})'),
           'joints': list(analysis.joint_names)}
    done = analysis.completed()
    if not done:
        return out
    it, e = analysis.series('rms_e')
    _, de = analysis.series('rms_de')
    out.update(first_iteration=int(it[0]), last_iteration=int(it[-1]),
               first_e=e[0].tolist(), last_e=e[-1].tolist(),
               ratio_e=(e[-1] / e[0]).tolist(), ratio_de=(de[-1] / de[0]).tolist())
    for pct in (5, 1):
        below = np.all(e <= pct / 100 * e[0], axis=1) & np.all(de <= pct / 100 * de[0], axis=1)
        out[f'first_below_{pct}pct'] = int(it[np.argmax(below)]) if below.any() else None
    if analysis.interface == 'jtc':
        _, offset = analysis.series('rms_offset')
        out.update(rms_offset=offset[-1].tolist())
        return out
    _, peak = analysis.series('peak_torque')
    _, sat = analysis.series('saturated_samples')
    out.update(peak_torque=np.nanmax(peak, axis=0).tolist(), saturated=int(np.nansum(sat)),
               effort_limits=list(analysis.limits),
               effort_consistency=effort_consistency(analysis))
    return out


def format_claims(c):
    """Format the claims, measured."""
    lines = []
    law = c.get('law') or {}
    name = ('the reference (r += L e, joint_trajectory_controller)' if 'jtc' in str(
        c.get('engine')) else law.get('law', 'kuc'))
    lines.append(f'robot {c.get("robot")}, engine {c.get("engine")}, law {name}')
    if c.get('skipped'):
        lines.append(skipped_line(c['skipped']))
    if 'ratio_e' not in c:
        lines.append('no trial was learned from: nothing to measure')
        return '\n'.join(lines)
    pct = lambda a: '[' + ', '.join(f'{100 * x:.3g}%' for x in a) + ']'  # noqa: E731
    lines.append(f'iteration {c["last_iteration"]} against {c["first_iteration"]}: rms e '
                 f'{pct(c["ratio_e"])}, rms de {pct(c["ratio_de"])} (per joint)')
    for p in (5, 1):
        hit = c.get(f'first_below_{p}pct')
        lines.append(f'first iteration with every rms error <= {p}% of the first: '
                     + (str(hit) if hit else 'none in this run'))
    if 'rms_offset' in c:
        lines.append('learned reference offset r - q_d of the last trial, rms per joint: ['
                     + ', '.join(f'{x:.3g}' for x in c['rms_offset']) + '] rad')
        return '\n'.join(lines)
    peak = ', '.join(f'{x:.3g}/{lim:.3g}' for x, lim in zip(c['peak_torque'],
                                                            c['effort_limits']))
    lines.append(f'peak |T| / effort limit per joint: {peak}; samples over a limit: '
                 f'{c["saturated"]}')
    gap = c['effort_consistency']
    if gap == gap:                 # not NaN: the plant recorded the torques it applied
        verdict = 'the torque that acted' if gap <= 1e-9 else 'NOT the torque that acted'
        lines.append(f'recorded effort vs the clipped command of the sample before: max gap '
                     f'{gap:.3g} N m ({verdict})')
    return '\n'.join(lines)


def plot(analysis, path, title=None):
    """Draw the learning curves, the tracking errors of the first and last trials, the torques."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    done = analysis.completed()
    if not done:
        raise BagError(f'{analysis.path}: no completed trial to plot')
    names = analysis.joint_names
    n = len(names)
    colors = plt.get_cmap('tab10').colors
    cols = min(n, 4)
    rows_j = int(np.ceil(n / cols))
    fig = plt.figure(figsize=(4.2 * max(cols, 3), 3.0 * (2 + 2 * rows_j)),
                     constrained_layout=True)
    grid = fig.add_gridspec(1 + 2 * rows_j, max(cols, 2))
    it, e = analysis.trial_series('rms_e')
    _, de = analysis.trial_series('rms_de')
    missed = [i for i, _ in analysis.skipped()]
    half = max(cols, 2) // 2
    for k, (vals, label, unit) in enumerate(((e, 'rms position error', 'rad'),
                                             (de, 'rms velocity error', 'rad/s'))):
        ax = fig.add_subplot(grid[0, k * half:(k + 1) * half])
        for j in range(n):
            ax.semilogy(it, vals[:, j], color=colors[j % 10], marker='.', ms=4, lw=1.2,
                        label=names[j])
        if missed:
            ax.plot(missed, [0.02] * len(missed), 'x', color='tab:red', ms=6,
                    transform=ax.get_xaxis_transform(), clip_on=False,
                    label=f'not completed ({len(missed)})')
        ax.set_title(f'learning curve: {label}', fontsize=10)
        ax.set_xlabel('trial')
        ax.set_ylabel(unit)
        ax.grid(alpha=0.3, which='both')
        ax.legend(fontsize=7, ncol=2)
    first, last = done[0], done[-1]
    t_s = first.times
    limits = np.asarray(analysis.limits, dtype=float)
    for j in range(n):
        r, c = divmod(j, cols)
        ax = fig.add_subplot(grid[1 + r, c])
        ax.plot(t_s, np.degrees(first.metrics['e'][:, j]), color=colors[3], lw=1.0,
                label=f'iteration {first.iteration}')
        ax.plot(t_s, np.degrees(last.metrics['e'][:, j]), color=colors[0], lw=1.2,
                label=f'iteration {last.iteration}')
        ax.set_title(f'{names[j]}: q_d - q', fontsize=9)
        ax.set_xlabel('t (s)')
        ax.set_ylabel('deg')
        ax.grid(alpha=0.3)
        if j == 0:
            ax.legend(fontsize=7)
        ax = fig.add_subplot(grid[1 + rows_j + r, c])
        if last.r is not None:          # a position-controlled robot: the learned reference
            ax.plot(t_s, np.degrees(last.r[:, j] - last.q_d[:, j]), color=colors[2], lw=1.0,
                    label='r - q_d (learned)')
            ax.set_title(f'{names[j]}: reference offset, iteration {last.iteration}',
                         fontsize=9)
            ax.set_xlabel('t (s)')
            ax.set_ylabel('deg')
            ax.grid(alpha=0.3)
            if j == 0:
                ax.legend(fontsize=7)
            continue
        ax.plot(t_s, last.T[:, j], color=colors[0], lw=1.0, label='T (last)')
        ax.plot(t_s, last.metrics['H'][:, j], color=colors[2], lw=1.0, ls='--',
                label='H (learned)')
        peak = np.nanmax(np.abs(last.T[:, j]))
        if limits[j] < 3 * peak:            # the limit is in view only where it matters
            for sign in (-1, 1):
                ax.axhline(sign * limits[j], color='grey', lw=0.8, ls=':')
        ax.set_title(f'{names[j]}: torque, iteration {last.iteration} (limit '
                     f'{limits[j]:.3g})', fontsize=9)
        ax.set_xlabel('t (s)')
        ax.set_ylabel('N m')
        ax.grid(alpha=0.3)
        if j == 0:
            ax.legend(fontsize=7)
    law = analysis.law().get('law', 'kuc')
    fig.suptitle(title or f'{analysis.arm.name}: joint-space ILC ({law}), '
                 f'{analysis.plant_settings.get("engine", "?")} '
                 f'({os.path.basename(analysis.path.rstrip(os.sep))})', fontsize=12)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


# The analysis interface every system offers (see ilc_ros.systems.base.AnalysisModule).
load = load_bag
table = format_table
figure = plot
