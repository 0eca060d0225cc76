"""jiang2002, issue 9: evidence for the 0.3-1 s transient, per-trial traces over the first 1.2 s.

    python bench/jiang2002_transient.py [--out DIR]   # writes transient_<case>.png, prints tables

In-process batch runs (seed 0, det_rel_min 0 so that no trial stops) of four cases: the code
before the fix (depth step stored one sample late), the paper's law with the aligned step, the
paper's law with true depths, and the variant (--robust). Per trial: the error after 1 s, the
largest deviation from s(0) exp(-K_d t) during 0.3-1 s, the smallest |det J-hat|, the depth
errors, ||J J-hat^-1 - I||, the depth update's loop gain kappa, the commanded rotation rate and
the share of estimates on the box edges.
"""

import argparse
import os
import sys

import matplotlib
import numpy as np

from ilc_ros.core.models.camera import image_jacobian  # noqa: I100
from ilc_ros.systems.jiang2002.core.batch import run_visual_batch, VisualExperiment
from ilc_ros.systems.jiang2002.core.law import VisualIlcConfig

F_PX, KD, DT = 1600.0, 10.0, 0.02
PRIOR = np.array(VisualIlcConfig().prior)


def traces(rec, G=50.0):
    """Per-sample diagnostics of one trial (pixels where it applies)."""
    n = len(rec.s)
    t = np.arange(n) * DT
    s = rec.s * F_PX
    dev = s - s[0][None] * np.exp(-KD * t)[:, None]
    xy = rec.extra['xy'].reshape(n, 3, 2)
    Zh, Zt = rec.depth_est, rec.extra['Z_true']
    Vp = rec.extra['twist_prime']
    Zo = rec.extra['Z_o']
    v = np.stack([np.stack([Vp[:, 0] - xy[:, j, 0] * Vp[:, 2],
                            Vp[:, 1] - xy[:, j, 1] * Vp[:, 2]], 1) for j in range(3)], 1)
    kappa = DT * G * np.sum(v ** 2, 2) / Zo[:, None] ** 4      # per-sample depth loop gain
    coupling = np.array([np.linalg.norm(image_jacobian(xy[k], Zt[k])
                                        @ np.linalg.inv(image_jacobian(xy[k], Zh[k]))
                                        - np.eye(6), 2) for k in range(n)])
    P = rec.extra['P_hat']               # estimates learned in this trial (for the next one)
    at_edge = np.mean(np.abs(np.abs(P - PRIOR[None]) - 0.05) < 1e-9, axis=(1, 2))
    u_l = rec.extra['u_l'] + rec.extra['u_ff']
    floor = 1e-3                         # plotted floor (exact zeros inside the deadzone)
    return dict(t=t, s=np.abs(s).max(1),  # noqa: C408
                dev=np.maximum(np.abs(dev).max(1), floor), dev_all=dev,
                s_d=np.maximum(np.abs(rec.s_delta).max(1) * F_PX, floor),
                u_l=np.maximum(np.linalg.norm(u_l, axis=1) * F_PX, floor),
                u_f=np.linalg.norm(rec.extra['u_f'], axis=1) * F_PX,
                zerr=np.maximum(100 * np.abs(Zh / Zt - 1).max(1), floor), det=rec.det_J,
                kappa=kappa.max(1), coupling=np.maximum(coupling, floor), at_edge=at_edge,
                omega=np.linalg.norm(rec.twist[:, 3:], axis=1))


def plot_case(recs, title, path, trials=(1, 2, 3, 5, 10), t_max=1.2):
    """Draw the eight traces of the chosen trials over the first ``t_max`` seconds."""
    import matplotlib.pyplot as plt
    eps = 0.12 * F_PX * np.exp(-KD * np.arange(len(recs[0].s)) * DT)
    fig, ax = plt.subplots(4, 2, figsize=(12, 13), sharex=True)
    ax = ax.ravel()
    names = [('s', 'max |s_j| (px) and deadzone width eps (black)', True),
             ('dev', 'max |s - s(0) e^{-Kd t}| (px)', True),
             ('s_d', 'max |s_Delta| (px)', True),
             ('u_l', '|u_l| (learned, incl. feedforward) (px/s)', True),
             ('u_f', '|u_f| = Kd |s| (px/s)', True),
             ('zerr', 'max |Z-hat/Z - 1| (%)', True),
             ('det', '|det J-hat|', True),
             ('coupling', '||J J-hat^-1 - I||_2', True)]
    for rec in recs:
        if rec.iteration not in trials:
            continue
        tr = traces(rec)
        m = tr['t'] <= t_max
        for a, (key, lab, logy) in zip(ax, names):
            a.plot(tr['t'][m], tr[key][m], label=f'trial {rec.iteration}')
    t = np.arange(len(eps)) * DT
    ax[0].plot(t[t <= t_max], eps[t <= t_max], 'k', lw=2, label='eps(t)')
    for a, (key, lab, logy) in zip(ax, names):
        a.set_title(lab, fontsize=10)
        if logy:
            a.set_yscale('log')
        a.grid(True, which='both', alpha=0.3)
    ax[0].legend(fontsize=8)
    ax[-1].set_xlabel('t (s)')
    ax[-2].set_xlabel('t (s)')
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def table(recs, label):
    """Print the per-trial numbers of one case."""
    print(f'--- {label}')
    print(' trial | rms t>=1s px | max|dev| 0.3-1s px | rms dev trial px | min|det| 0.3-1s | '
          'max Zerr% 0.3-1s | max||JJh^-1-I|| 0.3-1s | max kappa 0.3-1s | max |omega| rad/s | '
          'P-hat at box edge %')
    for rec in recs:
        tr = traces(rec)
        w = (tr['t'] >= 0.3) & (tr['t'] <= 1.0)
        after = np.sqrt(np.mean(rec.s[50:] ** 2)) * F_PX
        print(f' {rec.iteration:5d} | {after:12.4g} | {tr["dev"][w].max():8.1f} | '
              f'{np.sqrt(np.mean(tr["dev_all"] ** 2)):6.2f} | {tr["det"][w].min():9.2e} | '
              f'{tr["zerr"][w].max():6.1f} | {tr["coupling"][w].max():8.2f} | '
              f'{tr["kappa"][w].max():9.3g} | {tr["omega"][w].max():6.2f} | '
              f'{100 * tr["at_edge"][w].mean():5.1f}')


def main():
    """Run the cases, print the tables, write the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--out', default='.', help='folder for the figures')
    args = parser.parse_args()
    matplotlib.use('Agg')
    cases = [
        ('legacy', 'original code (depth step stored one sample late), paper law',
         {'depth_pairing': 'legacy'}, False),
        ('paper', 'paper law, aligned depth step (new default)', {}, False),
        ('ideal', 'paper law, true depths in J-hat', {}, True),
        # (det_rel_min = 0 in every case: the traces show what happens without the monitor)
        ('fixed', 'the variant: feedforward=reference, learning_shift=1, delta_smooth=1e-5',
         {'feedforward': 'reference', 'learning_shift': 1, 'delta_smooth': 1e-5}, False),
    ]
    for key, label, kw, ideal in cases:
        recs = run_visual_batch(VisualExperiment(config=VisualIlcConfig(det_rel_min=0.0, **kw),
                                                 n_iterations=10,
                                                 seed=0, ideal_jacobian=ideal))
        table(recs, label)
        plot_case(recs, f'seed 0: {label}', os.path.join(args.out, f'transient_{key}.png'))
    return 0


if __name__ == '__main__':
    sys.exit(main())
