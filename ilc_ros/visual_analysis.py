"""Analyse a visual-servoing bag: per-iteration table and Figs. 3-5 of Jiang and Unbehauen.

From the bag alone: the taught trajectories (/ilc/reference, pixels), the features of every
sample (/camera/features), the plant's verdicts (/ilc/trial_status) and the controller's
figures (/ilc/metrics: rms image error, |det J-hat| over the trial).

    ilc_visual_analyze BAG [--figure out.png]
"""

import argparse
import os
import sys

import numpy as np

from ilc_ros.core.errors import BagError

NS = 1_000_000_000


def _stamp(s):
    return int(s.sec) * NS + int(s.nanosec)


def load_visual_bag(path, allow_truncated=False):
    """Return a dict: reference (n, 6) px, dt, trials [dict], custom data."""
    from ilc_ros.conversions import parse_value
    from ilc_ros.recording import open_bag
    reader = open_bag(path, allow_truncated=allow_truncated)
    need = {'/ilc/reference', '/camera/features'}
    if need - set(reader.topics):
        raise BagError(f'{path} is not a visual-servoing bag: topics '
                       f'{sorted(need - set(reader.topics))} are missing')
    trials, feats, statuses, metrics = [], [], {}, {}
    for topic, _, _, msg in reader.messages(sorted(need | {'/ilc/trial_status',
                                                           '/ilc/metrics'})):
        if topic == '/ilc/reference':
            pts = msg.points
            trials.append({'start_ns': _stamp(msg.header.stamp),
                           'dt_ns': _stamp(pts[1].time_from_start),
                           'p_d': np.array([p.positions for p in pts], float)})
        elif topic == '/camera/features':
            feats.append((_stamp(msg.header.stamp),
                          [c for p in msg.polygon.points for c in (p.x, p.y)]))
        else:
            for st in msg.status:
                values = {kv.key: parse_value(kv.value) for kv in st.values}
                if st.name == 'plant_sim/trial':
                    statuses[values.get('start_ns')] = st.message
                elif st.name == 'ilc_controller/iteration':
                    metrics[values.get('start_ns')] = values
    if not trials:
        raise BagError(f'{path} holds no /ilc/reference')
    starts = np.array([t['start_ns'] for t in trials])
    for t in trials:
        t['p'] = np.full_like(t['p_d'], np.nan)
    for stamp, px in feats:
        i = int(np.searchsorted(starts, stamp, side='right')) - 1
        if i < 0 or len(px) != 6:
            continue
        t = trials[i]
        k, rem = divmod(stamp - t['start_ns'], t['dt_ns'])
        if not rem and k < len(t['p']):
            t['p'][k] = px
    for n, t in enumerate(trials, 1):
        t['index'] = n
        t['status'] = statuses.get(t['start_ns'], 'unknown')
        t['metrics'] = metrics.get(t['start_ns'])
        t['iteration'] = None if t['metrics'] is None else int(t['metrics']['iteration'])
        t['s'] = t['p_d'] - t['p']
    return {'path': str(path), 'trials': trials, 'custom_data': reader.custom_data}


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
    ax.set_xlim(0, 640)
    ax.set_ylim(480, 0)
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


def main(argv=None):
    """Console script ``ilc_visual_analyze``."""
    parser = argparse.ArgumentParser(prog='ilc_visual_analyze',
                                     description=__doc__.split('\n')[0])
    parser.add_argument('bag')
    parser.add_argument('--figure')
    parser.add_argument('--allow-truncated', action='store_true')
    args = parser.parse_args(argv)
    try:
        data = load_visual_bag(args.bag, args.allow_truncated)
        print(format_visual_table(data))
        base = args.bag if os.path.isdir(args.bag) else os.path.dirname(args.bag) or '.'
        print(f'figure: {plot_visual(data, args.figure or os.path.join(base, "figure.png"))}')
    except BagError as exc:
        print(f'ilc_visual_analyze: error: {exc}', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
