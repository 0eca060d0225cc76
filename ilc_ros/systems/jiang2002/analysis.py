"""Analyse a jiang2002 bag: per-iteration table, claims and Figs. 3-5 of Jiang and Unbehauen.

From the bag alone: the taught trajectories (ilc/reference, pixels), the features of every
sample (camera/features), the plant's verdicts (ilc/trial_status), the controller's figures
(ilc/metrics: rms image error, |det J-hat| over the trial) and the recorded settings (K_d, the
image size). ``ilc_analyze BAG`` runs it.
"""

import os

import numpy as np

from ilc_ros.bag.trials import finite, load_trials, skipped_line, stamp_ns
from ilc_ros.core.errors import BagError
from ilc_ros.systems.jiang2002 import SYSTEM

NS = 1_000_000_000


def _features(msg):
    """Parser for :meth:`BagTrials.samples`: three finite points, or None."""
    pts = msg.polygon.points
    px = [c for p in pts for c in (p.x, p.y)]
    if len(pts) != 3 or not finite(px):
        return None
    return stamp_ns(msg.header.stamp), np.asarray(px, dtype=float)


def load_visual_bag(path, allow_truncated=False):
    """Return a dict: trials [dict], custom data, K_d and image size from the recorded run."""
    bag = load_trials(path, allow_truncated=allow_truncated, expect_system=SYSTEM.name,
                      sample_topic='camera/features')
    if bag.topic('camera/features') not in bag.reader.topics:
        raise BagError(f'{path} is not a {SYSTEM.name} bag: camera/features is missing')
    trials = []
    for tr in bag.trials:
        # The controller learns (and reports figures) only from a trial that completed; one it
        # did not learn from has no figures, and its reason says why.
        reason = '' if tr.figures is not None else (tr.reason or
                                                    'not learned from by the controller')
        trials.append({'index': tr.index, 'start_ns': tr.start_ns, 'dt_ns': tr.dt_ns,
                       'p_d': tr.positions, 'p': np.full_like(tr.positions, np.nan),
                       'status': tr.status, 'metrics': tr.figures, 'iteration': tr.iteration,
                       'stop': tr.stop, 'reason': reason})
    by_index = {t['index']: t for t in trials}
    for tr, k, px in bag.samples('camera/features', _features):
        by_index[tr.index]['p'][k] = px
    for t in trials:
        t['s'] = t['p_d'] - t['p']
    ctrl = bag.settings(SYSTEM.node('controller').executable)
    plant = bag.settings(SYSTEM.node('plant').executable)
    return {'path': str(path), 'trials': trials, 'custom_data': bag.custom_data,
            'Kd': float(ctrl.get('Kd', 10.0)),
            'image_size': (int(plant.get('image_width', 640)),
                           int(plant.get('image_height', 480)))}


def fig4b_rms(trial, kd, dt):
    """Rms over the trial of s(t) - s(0) exp(-K_d t) of point 1 (px), from the bag's samples."""
    s = trial['s'][:, :2]
    if np.isnan(s).any():
        return float('nan')
    t = np.arange(len(s)) * dt
    return float(np.sqrt(np.mean((s - s[0][None] * np.exp(-kd * t)[:, None]) ** 2)))


def visual_claims(data):
    """Measure the paper's Fig. 4 claims and the error floor, from the bag alone.

    The rms image error for t >= 1 s per trial is recomputed from the recorded features and the
    reference (not taken from the controller's report); Fig. 4b is trial 5's deviation of point
    1 from s(0) exp(-K_d t); the relapse is the worst ratio of a trial to the one before among
    the first 10; |det J-hat| comes from the controller's figures.
    """
    learned = [t for t in data['trials'] if t['metrics'] is not None]
    if not learned:
        return {}
    dt = learned[0]['dt_ns'] / NS
    k0 = int(round(1.0 / dt))
    err = []
    for t in learned:
        s = t['s'][k0:]
        err.append(float(np.sqrt(np.mean(s ** 2))) if not np.isnan(s).any() else float('nan'))
    err = np.array(err)
    out = {'iterations': [t['iteration'] for t in learned], 'rms_px_after': err.tolist()}
    if len(err) >= 5:
        ratios = err[1:5] / err[:4]
        out['fall_ratios_1_5'] = ratios.tolist()
        out['claim_geometric_fall'] = bool(np.all(ratios < 1.0))
        five = next((t for t in learned if t['iteration'] == 5), None)
        if five is not None:
            out['fig4b_rms_px'] = fig4b_rms(five, data.get('Kd', 10.0), dt)
    first10 = err[:10]
    if len(first10) >= 2:
        out['worst_relapse_1_10'] = float(np.max(first10[1:] / first10[:-1]))
    if len(err) >= 10:
        out['error_trial_10'] = float(err[9])
    if len(err) >= 15:
        best = float(np.min(err[4:15]))
        out['hold_ratio'] = float(np.max(err[-5:]) / best)
    out['best'] = float(np.nanmin(err))
    out['last'] = float(err[-1])
    out['stopped_trials'] = sum(t['metrics'] is None for t in data['trials'])
    out['stops'] = [(t['index'], t['reason']) for t in data['trials'] if t['metrics'] is None]
    monitor = [t for t in data['trials'] if t.get('stop') and 'det' in t['stop'].get('reason', '')]
    out['monitor_stops'] = [(t['index'], float(t['stop'].get('t', float('nan'))),
                             float(t['stop'].get('det', float('nan')))) for t in monitor]
    dets = [t['metrics'].get('min_det') for t in learned]
    dets += [d for _, _, d in out['monitor_stops']]
    dets = [d for d in dets if isinstance(d, (int, float)) and np.isfinite(d)]
    out['min_det'] = float(min(dets)) if dets else float('nan')
    return out


def format_visual_claims(c):
    """Format :func:`visual_claims`."""
    if not c:
        return ''
    lines = []
    if 'fall_ratios_1_5' in c:
        r = ', '.join(f'{x:.2f}' for x in c['fall_ratios_1_5'])
        lines.append(f'Fig. 4: error after 1 s falls by [{r}] per trial over trials 1-5 -> '
                     f'geometric fall {"holds" if c["claim_geometric_fall"] else "does NOT hold"}')
    if 'fig4b_rms_px' in c:
        lines.append(f'Fig. 4b: trial 5, point 1 follows s(0) exp(-K_d t) to '
                     f'{c["fig4b_rms_px"]:.3g} px rms over the trial (target <= 1 px)')
    if 'worst_relapse_1_10' in c:
        lines.append(f'worst trial-to-trial ratio over the first 10 trials: '
                     f'{c["worst_relapse_1_10"]:.3g} (target <= 1.5)')
    if 'error_trial_10' in c:
        lines.append(f'error floor: {c["error_trial_10"]:.3g} px at trial 10 (target <= 0.01)')
    if 'hold_ratio' in c:
        lines.append(f'hold: the last 5 trials are within {c["hold_ratio"]:.3g}x of the best of '
                     'trials 5-15 (target <= 3)')
    lines.append(f'rms image error after 1 s: best {c["best"]:.4g} px, last {c["last"]:.4g} px '
                 f'(trial {c["iterations"][-1]}); smallest |det J-hat| {c["min_det"]:.3g}')
    stops = c.get('stops') or []
    lines.append(skipped_line(stops) or 'every trial completed')
    hits = c.get('monitor_stops') or []
    if hits:
        lines.append(f'singularity monitor: {len(hits)} trials stopped, the first at trial '
                     f'{hits[0][0]} (t = {hits[0][1]:.2f} s); none of them was learned from')
    return '\n'.join(lines)


def write_visual_csv(data, path):
    """One row per trial: iteration, status, rms image errors, smallest |det J-hat|.

    A trial that did not complete (stopped by the monitor, aborted) has ``completed`` false, its
    ``reason`` and empty figures.
    """
    import csv
    with open(path, 'w', encoding='utf-8', newline='') as f:
        writer = csv.writer(f)
        writer.writerow(['trial', 'iteration', 'status', 'completed', 'reason',
                         'rms_px_after_1s', 'rms_px', 'min_det'])
        for t in data['trials']:
            m = t['metrics'] or {}
            writer.writerow([str(t['index']), '' if t['iteration'] is None else
                             str(t['iteration']), t['status'].split(':')[0],
                             'false' if t['reason'] else 'true', t['reason'],
                             *(repr(float(m[k])) if isinstance(m.get(k), (int, float)) else ''
                               for k in ('rms_px_after', 'rms_px', 'min_det'))])


def format_visual_table(data):
    """Per-trial table (text)."""
    lines = ['trial iter status      rms_px_after_1s  rms_px    min|detJ|',
             '(image error of all six coordinates, pixels; |det J-hat| of the estimate)']
    for t in data['trials']:
        m = t['metrics']
        it = '-' if t['iteration'] is None else str(t['iteration'])
        status = ('complete' if not t['reason'] else 'stopped' if t['stop'] is not None
                  else 'aborted' if t['status'].startswith('aborted') else 'partial')
        if m is None:
            lines.append(f'{t["index"]:5d} {it:>4} {status:<10} no figures: {t["reason"]}')
            continue
        lines.append(f'{t["index"]:5d} {it:>4} {status:<10} {m["rms_px_after"]:15.4g} '
                     f'{m["rms_px"]:8.4g} {m["min_det"]:12.3g}')
    return '\n'.join(lines)


def plot_visual(data, path, kd=10.0):
    """Draw the taught trajectories, point 1's error, the per-iteration error and |det J|."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    learned = [t for t in data['trials'] if t['metrics'] is not None]
    if not learned:
        raise BagError(f'{data["path"]}: no learned trial to plot')
    fig, axes = plt.subplots(2, 2, figsize=(13, 10), constrained_layout=True)
    ax = axes[0, 0]
    p_d = learned[0]['p_d']
    for j, c in enumerate(('tab:red', 'tab:green', 'tab:blue')):
        ax.plot(p_d[:, 2 * j], p_d[:, 2 * j + 1], color=c, lw=2, label=f'P{j + 1} taught')
        ax.plot(p_d[0, 2 * j], p_d[0, 2 * j + 1], 'o', color=c)
    width, height = data.get('image_size', (640, 480))
    ax.set_xlim(0, width)
    ax.set_ylim(height, 0)
    ax.set_aspect('equal')
    ax.set_title('Fig. 3: desired image trajectories (pixels)', fontsize=10)
    ax.legend(fontsize=8)
    ax = axes[0, 1]
    dt = learned[0]['dt_ns'] / NS
    t_s = np.arange(len(p_d)) * dt
    for t, ls in ((learned[0], '-'), (learned[min(4, len(learned) - 1)], '--')):
        s1 = t['s'][:, :2]
        for c, comp in enumerate('uv'):
            ax.plot(t_s, s1[:, c], ls=ls, color=('tab:purple', 'tab:orange')[c],
                    label=f'iteration {t["iteration"]}: {comp} error')
        if t is not learned[0]:
            ax.plot(t_s, s1[0, 0] * np.exp(-kd * t_s), color='k', lw=0.8, ls=':',
                    label='s(0) exp(-K_d t), u')
            ax.plot(t_s, s1[0, 1] * np.exp(-kd * t_s), color='grey', lw=0.8, ls=':',
                    label='s(0) exp(-K_d t), v')
    ax.set_title('Fig. 4: error of feature point 1', fontsize=10)
    ax.set_xlabel('t (s)')
    ax.set_ylabel('px')
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    ax = axes[1, 0]
    # Per trial: one that did not complete is a gap in the lines and a red line, not a value.
    trials = [t['index'] for t in data['trials']]
    nan = float('nan')
    ax.semilogy(trials, [(t['metrics'] or {}).get('rms_px_after', nan) for t in data['trials']],
                'o-', ms=3, label='rms image error, t >= 1 s')
    ax.semilogy(trials, [(t['metrics'] or {}).get('rms_px', nan) for t in data['trials']],
                '.-', ms=3, alpha=0.6, label='rms image error, whole trial')
    stopped = [t['index'] for t in data['trials'] if t['metrics'] is None]
    for x in stopped:
        ax.axvline(x, color='tab:red', alpha=0.3)
    ax.set_title('error per trial' + (f' (red: {len(stopped)} trials not completed, no '
                                      'figures)' if stopped else ''), fontsize=10)
    ax.set_xlabel('trial')
    ax.set_ylabel('px')
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which='both')
    ax = axes[1, 1]
    for t in (learned[0], learned[min(4, len(learned) - 1)], learned[-1]):
        det = np.asarray(t['metrics'].get('det_J', []), float)
        if det.size:
            ax.semilogy(np.arange(det.size) * dt, det, label=f'iteration {t["iteration"]}')
    ax.set_title('Fig. 5: |det J-hat| over the trial', fontsize=10)
    ax.set_xlabel('t (s)')
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which='both')
    fig.suptitle('Jiang-Unbehauen teaching by showing '
                 f'({os.path.basename(data["path"].rstrip(os.sep))})', fontsize=12)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# The analysis interface every system offers (see ilc_ros.systems.base.SystemSpec.analysis).
load = load_visual_bag
table = format_visual_table
claims = visual_claims
format_claims = format_visual_claims
write_csv = write_visual_csv


def figure(data, path):
    """Draw the figure of :func:`plot_visual` with the recorded K_d."""
    return plot_visual(data, path, kd=data.get('Kd', 10.0))
