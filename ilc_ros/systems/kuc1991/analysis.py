"""Analyse a kuc1991 bag: per-iteration table, the paper's claims, Figs. 3-6 of Kuc, Nam and Lee.

Everything is recomputed from the bag alone: the reference (ilc/reference), the measured
samples (joint_states), the commands (joint_commands), the plant's verdict on each trial
(ilc/trial_status) and the gains each trial ran with (ilc/metrics). The feedback torque is
``T_e = K e + L de`` with the trial's gains, the feedforward ``H = T - T_e`` (whatever the
learning law). The law and its parameters come from the recorded controller settings
(``law``: kuc, norm_optimal or pd_q; bags recorded before the laws existed are kuc).
``ilc_analyze BAG`` runs it (it reads the system from the bag's metadata).
"""

import os

import numpy as np

from ilc_ros.bag import joint_space
from ilc_ros.bag.joint_space import BagAnalysis, TrialData  # noqa: F401 -- the data it returns
from ilc_ros.bag.trials import skipped_line
from ilc_ros.core.errors import BagError
from ilc_ros.core.models.puma560 import PUMA560_KUC
from ilc_ros.systems.kuc1991 import SYSTEM

NS = 1_000_000_000


def load_bag(path, allow_truncated=False):
    """Read a kuc1991 bag (:func:`ilc_ros.bag.joint_space.load_bag`; Table I's limits)."""
    def limits(bag, names):
        plant = bag.settings(SYSTEM.node('plant').executable)
        return plant.get('torque_limits', PUMA560_KUC.torque_limits)
    return joint_space.load_bag(path, SYSTEM, limits, allow_truncated)


format_table = joint_space.format_table
write_csv = joint_space.write_csv


def paper_claims(analysis, payload_trial=None, settle=10):
    """Check the paper's claims on the learned trials; returns a dict of numbers and verdicts.

    * rms position and velocity errors after 30 iterations below 1% of iteration 1;
    * role exchange (Fig. 4): sum H^2 rises, sum T_e^2 falls;
    * payload (Fig. 6): the errors jump at the first payload trial and fall back within about
      ``settle`` iterations (rule used here: every rms error below 10% of its jump); also the
      first iteration at which every rms error is again below 1% of iteration 1.
    """
    out = {'law': analysis.law(), 'skipped': analysis.skipped()}
    if not analysis.completed():
        return {}
    it, e = analysis.series('rms_e')
    _, peak = analysis.series('peak_torque')
    _, sat = analysis.series('saturated_samples')
    _, de = analysis.series('rms_de')
    _, h2 = analysis.series('sum_H2')
    _, te2 = analysis.series('sum_Te2')
    by_it = {int(i): k for k, i in enumerate(it)}
    first = by_it.get(1, 0)
    if 30 in by_it:
        k = by_it[30]
        out['ratio_e_30'] = e[k] / e[first]
        out['ratio_de_30'] = de[k] / de[first]
        out['claim_1pct_after_30'] = bool(np.all(out['ratio_e_30'] < 0.01)
                                          and np.all(out['ratio_de_30'] < 0.01))
        out['role_exchange'] = bool(np.all(h2[k] > te2[k]) and np.all(te2[k] < te2[first])
                                    and np.all(h2[k] > h2[first]))
    if payload_trial is None:
        loads = [t.iteration for t in analysis.completed()
                 if not np.isnan(t.payload_mass) and t.payload_mass > 0]
        payload_trial = min(loads) if loads else None
    below = np.all(e / e[first] < 0.01, axis=1) & np.all(de / de[first] < 0.01, axis=1)
    before = it < payload_trial if payload_trial else np.ones(len(it), bool)
    hits = it[below & before]
    out['first_iteration_below_1pct'] = int(hits[0]) if len(hits) else None
    out['peak_torque_before'] = peak[before].max(axis=0) if before.any() else None
    out['saturated_before'] = sat[before].sum(axis=0) if before.any() else None
    if (~before).any():
        out['peak_torque_after'] = peak[~before].max(axis=0)
        out['saturated_after'] = sat[~before].sum(axis=0)
    if payload_trial and payload_trial in by_it and payload_trial - 1 in by_it:
        k0, k1 = by_it[payload_trial - 1], by_it[payload_trial]
        out['payload_trial'] = payload_trial
        out['jump_e'] = e[k1] / e[k0]
        out['jump_de'] = de[k1] / de[k0]
        after = payload_trial + settle
        back = it[(it >= payload_trial) & below]
        out['first_iteration_below_1pct_with_payload'] = int(back[0]) if len(back) else None
        if after in by_it:
            k2 = by_it[after]
            out['recovered_e'] = e[k2] / e[k1]
            out['recovered_de'] = de[k2] / de[k1]
            out['after_settle_vs_first_e'] = e[k2] / e[first]
            out['after_settle_vs_first_de'] = de[k2] / de[first]
            out['claim_payload_recovers'] = bool(np.all(out['jump_e'] > 1)
                                                 and np.all(out['recovered_e'] < 0.1)
                                                 and np.all(out['recovered_de'] < 0.1))
    return out


def plot(analysis, path, title=None):
    """Draw Figs. 3-6 of the paper from the bag into one PNG."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    done = analysis.completed()
    if not done:
        raise BagError(f'{analysis.path}: no completed trial to plot')
    by_it = {t.iteration: t for t in done}
    names = analysis.joint_names
    n = len(names)
    colors = plt.get_cmap('tab10').colors
    fig = plt.figure(figsize=(15, 15), constrained_layout=True)
    grid = fig.add_gridspec(4, n)
    first = done[0]
    late = by_it.get(30) or done[min(29, len(done) - 1)]
    payload_it = next((t.iteration for t in done if t.payload_mass > 0), None)
    t_s = first.times
    for j in range(n):
        for row, (key, dkey, unit) in enumerate((('q', 'q_d', 'rad'), ('dq', 'dq_d', 'rad/s'))):
            ax = fig.add_subplot(grid[row, j])
            ax.plot(t_s, getattr(first, dkey)[:, j], color='k', ls=':', lw=2, label='desired')
            ax.plot(t_s, getattr(first, key)[:, j], color=colors[3], lw=1.2,
                    label=f'iteration {first.iteration} (no learning)')
            ax.plot(t_s, getattr(late, key)[:, j], color=colors[0], lw=1.2,
                    label=f'iteration {late.iteration}')
            ax.set_title(f'{names[j]}: {"position" if row == 0 else "velocity"} (Fig. 3)',
                         fontsize=10)
            ax.set_xlabel('t (s)')
            ax.set_ylabel(unit)
            ax.grid(alpha=0.3)
            if j == 0 and row == 0:
                ax.legend(fontsize=8, loc='upper right', framealpha=0.9)
        ax = fig.add_subplot(grid[2, j])
        picks = [done[0].iteration, late.iteration]
        if payload_it:
            picks = [payload_it - 1, payload_it, min(payload_it + 10, done[-1].iteration),
                     done[-1].iteration]
        for c, it in enumerate(p for p in picks if p in by_it):
            tr = by_it[it]
            ax.plot(t_s, np.degrees(tr.metrics['e'][:, j]), lw=1.0, color=colors[c],
                    label=f'iteration {it}' + (' (payload)' if tr.payload_mass > 0 else ''))
        ax.set_title(f'{names[j]}: position error q_d - q'
                     + (' around the payload (Fig. 5)' if payload_it else ''),
                     fontsize=10)
        ax.set_xlabel('t (s)')
        ax.set_ylabel('deg')
        ax.grid(alpha=0.3)
        if j == 0:
            ax.legend(fontsize=8)
    # Per trial (= iteration when every trial completes): a trial that did not complete is a
    # gap in the lines and a red marker on the axis, never a value.
    it, h2 = analysis.trial_series('sum_H2')
    _, te2 = analysis.trial_series('sum_Te2')
    _, e = analysis.trial_series('rms_e')
    _, de = analysis.trial_series('rms_de')
    missed = [i for i, _ in analysis.skipped()]

    def mark_missed(ax):
        if missed:
            ax.plot(missed, [0.02] * len(missed), 'x', color='tab:red', ms=6,
                    transform=ax.get_xaxis_transform(), clip_on=False,
                    label=f'not completed ({len(missed)})')

    ax = fig.add_subplot(grid[3, 0])
    # H^1 = 0 (bar rounding: T - T_e from the bag) has no place on a log axis
    h2 = np.where(h2 > 1e-9 * np.nanmax(h2), h2, np.nan)
    for j in range(n):
        ax.semilogy(it, h2[:, j], color=colors[j], lw=1.5, label=f'sum H^2, {names[j]}')
        ax.semilogy(it, te2[:, j], color=colors[j], lw=1.2, ls='--',
                    label=f'sum T_e^2, {names[j]}')
    mark_missed(ax)
    ax.set_title('Fig. 4: role exchange', fontsize=10)
    ax.set_xlabel('trial')
    ax.set_ylabel('N^2 m^2')
    ax.legend(fontsize=7, ncol=2)
    for col, (vals, label, unit) in enumerate(((e, 'rms position error', 'rad'),
                                               (de, 'rms velocity error', 'rad/s')), start=1):
        ax = fig.add_subplot(grid[3, min(col, n - 1)])
        for j in range(n):
            ax.semilogy(it, vals[:, j], color=colors[j], marker='.', ms=3, lw=1,
                        label=names[j])
        payload_trial = next((t.index for t in done if t.payload_mass > 0), None)
        if payload_trial:
            ax.axvline(payload_trial - 0.5, color='grey', ls='--', lw=1)
            ax.text(payload_trial, ax.get_ylim()[1], ' payload', va='top', fontsize=8,
                    color='grey')
        mark_missed(ax)
        ax.set_title(f'Fig. 6: {label}', fontsize=10)
        ax.set_xlabel('trial')
        ax.set_ylabel(unit)
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3, which='both')
    fig.suptitle(title or f'Kuc-Nam-Lee learning control, PUMA 560 joints 1-3 '
                 f'({os.path.basename(analysis.path.rstrip(os.sep))})', fontsize=13)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def format_claims(c):
    """Format the paper's claims, measured."""
    pct = lambda a: '[' + ', '.join(f'{100 * x:.2f}%' for x in a) + ']'  # noqa: E731
    lines = []
    law = c.get('law')
    if law:
        rest = ', '.join(f'{k} {v}' for k, v in law.items() if k != 'law')
        lines.append(f'learning law: {law["law"]}' + (f' ({rest})' if rest else ''))
    skipped = skipped_line(c.get('skipped') or [])
    if skipped:
        lines.append(skipped)
    if 'ratio_e_30' in c:
        lines.append(f'after 30 iterations: rms e = {pct(c["ratio_e_30"])}, rms de = '
                     f'{pct(c["ratio_de_30"])} of iteration 1 -> paper claim (< 1%) '
                     f'{"holds" if c["claim_1pct_after_30"] else "does NOT hold"}')
        first_hit = c.get('first_iteration_below_1pct')
        lines.append('first iteration with every rms error < 1% of iteration 1: '
                     + (str(first_hit) if first_hit else 'none before the payload'))
        lines.append(f'role exchange (sum H^2 > sum T_e^2 at 30, T_e^2 fell, H^2 rose): '
                     f'{"yes" if c["role_exchange"] else "no"}')
    if 'jump_e' in c:
        jump = ', '.join(f'{x:.3g}x' for x in c['jump_e'])
        line = f'payload at iteration {c["payload_trial"]}: rms e jumps [{jump}]'
        if 'recovered_e' in c:
            line += (f'; 10 iterations later rms e = {pct(c["recovered_e"])}, rms de = '
                     f'{pct(c["recovered_de"])} of the jump -> recovers: '
                     f'{"yes" if c["claim_payload_recovers"] else "no"} (rule: both < 10%); '
                     f'vs iteration 1: rms e {pct(c["after_settle_vs_first_e"])}, rms de '
                     f'{pct(c["after_settle_vs_first_de"])}')
        back = c.get('first_iteration_below_1pct_with_payload')
        line += ('; every rms error < 1% of iteration 1 again at iteration '
                 + (str(back) if back else 'never (in this run)'))
        lines.append(line)
    torque = lambda a: '[' + ', '.join(f'{x:.1f}' for x in a) + ']'  # noqa: E731
    count = lambda a: '[' + ', '.join(f'{int(x)}' for x in a) + ']'  # noqa: E731
    if c.get('peak_torque_before') is not None:
        line = (f'peak |T| (N m) {torque(c["peak_torque_before"])}, samples over the torque limit '
                f'{count(c["saturated_before"])} (all trials before the payload)')
        if c.get('peak_torque_after') is not None:
            line += (f'; with the payload {torque(c["peak_torque_after"])}, '
                     f'{count(c["saturated_after"])}')
        lines.append(line)
    return '\n'.join(lines)


# The analysis interface every system offers (see ilc_ros.systems.base.SystemSpec.analysis).
load = load_bag
table = format_table
claims = paper_claims
figure = plot
