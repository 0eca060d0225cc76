"""Analyse a jiang2002 bag: per-iteration table, claims and Figs. 3-5 of Jiang and Unbehauen.

From the bag alone: the taught trajectories (ilc/reference, pixels), the features of every
sample (camera/features), the plant's verdicts (ilc/trial_status), the controller's figures
(ilc/metrics: rms image error, |det J-hat| over the trial) and the recorded settings (K_d, the
image size). ``ilc_analyze BAG`` runs it.
"""

import os

import numpy as np

from ilc_ros.bag.trials import finite, load_trials, stamp_ns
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
        trials.append({'index': tr.index, 'start_ns': tr.start_ns, 'dt_ns': tr.dt_ns,
                       'p_d': tr.positions, 'p': np.full_like(tr.positions, np.nan),
                       'status': tr.status, 'metrics': tr.figures, 'iteration': tr.iteration})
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


def visual_claims(data):
    """Measure the paper's Fig. 4 claims: a geometric fall over the first trials, the floor."""
    learned = [t for t in data['trials'] if t['metrics'] is not None]
    if not learned:
        return {}
    err = np.array([t['metrics']['rms_px_after'] for t in learned])
    out = {'iterations': [t['iteration'] for t in learned], 'rms_px_after': err.tolist()}
    if len(err) >= 5:
        ratios = err[1:5] / err[:4]
        out['fall_ratios_1_5'] = ratios.tolist()
        out['claim_geometric_fall'] = bool(np.all(ratios < 1.0))
    out['best'] = float(err.min())
    out['last'] = float(err[-1])
    out['stopped_trials'] = sum(t['metrics'] is None for t in data['trials'])
    dets = [t['metrics'].get('min_det') for t in learned]
    dets = [d for d in dets if isinstance(d, (int, float))]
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
    lines.append(f'rms image error after 1 s: best {c["best"]:.4g} px, last {c["last"]:.4g} px '
                 f'(trial {c["iterations"][-1]}); {c["stopped_trials"]} trials stopped or '
                 f'aborted; smallest |det J-hat| {c["min_det"]:.3g}')
    return '\n'.join(lines)


def write_visual_csv(data, path):
    """One row per trial: iteration, status, rms image errors, smallest |det J-hat|."""
    with open(path, 'w', encoding='utf-8') as f:
        f.write('trial,iteration,status,rms_px_after_1s,rms_px,min_det\n')
        for t in data['trials']:
            m = t['metrics'] or {}
            f.write(','.join([str(t['index']), '' if t['iteration'] is None else
                              str(t['iteration']), t['status'].split(':')[0],
                              *(repr(float(m[k])) if isinstance(m.get(k), (int, float)) else ''
                                for k in ('rms_px_after', 'rms_px', 'min_det'))]) + '\n')


def format_visual_table(data):
    """Per-trial table (text)."""
    lines = ['trial iter status      rms_px_after_1s  rms_px    min|detJ|',
             '(image error of all six coordinates, pixels; |det J-hat| of the estimate)']
    for t in data['trials']:
        m = t['metrics']
        it = '-' if t['iteration'] is None else str(t['iteration'])
        status = 'complete' if t['status'] == 'complete' else 'aborted'
        if m is None:
            lines.append(f'{t["index"]:5d} {it:>4} {status:<10} ({t["status"]})')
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
    its = [t['iteration'] for t in learned]
    ax.semilogy(its, [t['metrics']['rms_px_after'] for t in learned], 'o-', ms=3,
                label='rms image error, t >= 1 s')
    ax.semilogy(its, [t['metrics']['rms_px'] for t in learned], '.-', ms=3, alpha=0.6,
                label='rms image error, whole trial')
    stopped = [t['index'] for t in data['trials'] if t['metrics'] is None]
    for x in stopped:
        ax.axvline(x, color='tab:red', alpha=0.3)
    ax.set_title('error per iteration' + (f' (red: {len(stopped)} stopped trials)'
                                          if stopped else ''), fontsize=10)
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
