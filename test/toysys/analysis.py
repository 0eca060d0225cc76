"""The toy pendulum's analysis of a bag (the per-trial rms error the controller reported)."""

import csv
import math

from ilc_ros.bag.trials import load_trials


def load(bag, allow_truncated=False):
    """Read the trials of the bag."""
    return load_trials(bag, allow_truncated, expect_system='toy_pendulum')


def _rms(trial):
    value = (trial.figures or {}).get('rms_e')
    return float('nan') if value is None else float(value)


def table(data):
    """Return one line per trial."""
    return '\n'.join(f'{t.index:3d}  {t.status:10s}  rms e {_rms(t):.4e} rad'
                     for t in data.trials)


def claims(data):
    """Return the one claim: the last learned trial's error is below a tenth of the first's."""
    rms = [_rms(t) for t in data.trials if not math.isnan(_rms(t))]
    return {'ratio': rms[-1] / rms[0] if len(rms) > 1 else float('nan')}


def format_claims(c):
    """Return the claim as text."""
    return f'last / first rms error: {c["ratio"]:.3g}'


def figure(data, path):
    """Draw the learning curve."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(5, 3))
    ax.semilogy([t.index for t in data.trials], [_rms(t) for t in data.trials], 'o-')
    ax.set_xlabel('trial')
    ax.set_ylabel('rms e (rad)')
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def write_csv(data, path):
    """Write trial, status, rms_e."""
    with open(path, 'w', newline='', encoding='utf-8') as f:
        w = csv.writer(f)
        w.writerow(['trial', 'status', 'rms_e'])
        for t in data.trials:
            w.writerow([t.index, t.status, _rms(t)])
