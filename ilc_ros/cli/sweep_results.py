"""ilc_sweep, stage 3: the outputs: ``results.csv`` and the summary figure.

``results.csv`` has one row per configuration and trial with every figure of the batch run (a
failed configuration is one row with its error). A trial that did not complete (the batch run
says ``completed`` false, and why in ``reason``) keeps its row with NaN or empty figures; the
summary figure and the summary lines skip it and say so.
"""

import csv
import json
import os


def _columns(name, value):
    """Flatten a figure: a number -> one column; a list of numbers -> name_1..name_n."""
    if isinstance(value, list) and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                       for v in value):
        return [(f'{name}_{i + 1}', v) for i, v in enumerate(value)]
    if isinstance(value, (list, dict)):
        return [(name, json.dumps(value))]
    return [(name, value)]


def _cell(value):
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return repr(value)
    if value is None:
        return ''
    if isinstance(value, (list, dict)):
        return json.dumps(value)
    return str(value)


def write_csv(records, path):
    """One row per configuration and trial (a failed configuration: one row, its error).

    ``trial`` numbers the rows of a configuration (the batch runs give one per trial);
    ``completed`` and ``reason`` come from the batch run (true and '' where it does not say).
    """
    grid_names = list(dict.fromkeys(k for r in records for k in r['grid']))
    head = ['config', 'index', *grid_names, 'seed', 'status', 'error', 'seconds', 'stacked',
            'iteration', 'trial', 'completed', 'reason']
    figure_cols, rows = [], []
    for r in sorted(records, key=lambda r: r['index']):
        base = {'config': r['key'], 'index': r['index'], 'seed': r['seed'],
                'status': r['status'], 'error': r.get('error', ''),
                'seconds': r.get('seconds'), 'stacked': r.get('stacked', 1), **r['grid']}
        if r['status'] != 'ok' or not r.get('rows'):
            rows.append(base)
            continue
        for number, figures in enumerate(r['rows'], start=1):
            row = dict(base, trial=number, completed=True, reason='')
            for name, value in figures.items():
                for col, v in _columns(name, value):
                    if col not in head and col not in figure_cols:
                        figure_cols.append(col)
                    row[col] = v
            rows.append(row)
    cols = head + figure_cols
    tmp = f'{path}.tmp-{os.getpid()}'
    with open(tmp, 'w', encoding='utf-8', newline='') as f:
        writer = csv.writer(f)
        writer.writerow(cols)
        for row in rows:
            writer.writerow([_cell(row.get(c)) for c in cols])
    os.replace(tmp, path)
    return path


def incomplete_trials(record):
    """``(trial, reason)`` of the trials of a configuration that did not complete."""
    if record['status'] != 'ok':
        return []
    return [(i, r.get('reason') or 'not completed')
            for i, r in enumerate(record.get('rows') or [], start=1)
            if r.get('completed', True) is False]


def summary_status(record, iteration):
    """``''`` if the summary value exists, else ``failed`` or ``not completed`` (no figure)."""
    if record['status'] != 'ok':
        return 'failed'
    done = {r.get('iteration', i + 1) for i, r in enumerate(record['rows'])
            if r.get('completed', True) is not False}
    return '' if {1, iteration} <= done else 'not completed'


def summary_value(record, figure, iteration):
    """Return the max over channels of ``figure(iteration) / figure(1)`` (NaN if missing).

    Only trials that completed count: an iteration whose trial did not complete is missing.
    """
    import numpy as np
    if record['status'] != 'ok':
        return float('nan')
    rows = {r.get('iteration', i + 1): r for i, r in enumerate(record['rows'])
            if r.get('completed', True) is not False}
    first, last = rows.get(1), rows.get(iteration)
    if first is None or last is None or figure not in last:
        return float('nan')
    a = np.asarray(last[figure], dtype=float).reshape(-1)
    b = np.asarray(first[figure], dtype=float).reshape(-1)
    with np.errstate(divide='ignore', invalid='ignore'):
        return float(np.max(a / b))


def plot_summary(records, grid, figure, iteration, path, title=''):
    """Draw the summary figure: the figure's ratio to iteration 1 over the grid."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    import numpy as np

    label = f'max over joints of {figure}(iteration {iteration}) / {figure}(iteration 1)'
    fig, ax = plt.subplots(figsize=(8, 6), constrained_layout=True)
    short = lambda v: json.dumps(v) if not isinstance(v, list) or len(set(map(str, v))) > 1 \
        else json.dumps(v[0])  # noqa: E731
    by_combo, why = {}, {}
    for r in records:
        key = tuple(json.dumps(r['grid'][g[0]]) for g in grid)
        by_combo.setdefault(key, []).append(summary_value(r, figure, iteration))
        why.setdefault(key, summary_status(r, iteration))
    mean = {k: float(np.nanmean(v)) if np.isfinite(v).any() else float('nan')
            for k, v in by_combo.items()}
    if len(grid) == 2:
        xs, ys = grid[0][3], grid[1][3]
        Z = np.array([[mean.get((json.dumps(x), json.dumps(y)), np.nan) for x in xs]
                      for y in ys])
        logz = np.log10(np.where(Z > 0, Z, np.nan))
        im = ax.imshow(logz, origin='lower', cmap='viridis_r', aspect='auto')
        fig.colorbar(im, ax=ax, label=f'log10 ({label})')
        for i in range(len(ys)):
            for j in range(len(xs)):
                key = (json.dumps(xs[j]), json.dumps(ys[i]))
                text = f'{100 * Z[i, j]:.3g}%' if np.isfinite(Z[i, j]) else \
                    why.get(key) or 'failed'
                ax.text(j, i, text, ha='center', va='center', fontsize=8, color='k',
                        bbox={'facecolor': 'w', 'alpha': 0.7, 'linewidth': 0})
        ax.set_xticks(range(len(xs)), [short(x) for x in xs])
        ax.set_yticks(range(len(ys)), [short(y) for y in ys])
        ax.set_xlabel(grid[0][0])
        ax.set_ylabel(grid[1][0])
    else:
        keys = list(by_combo)
        values = [mean[k] for k in keys]
        names = [', '.join(short(json.loads(x)) for x in k) for k in keys] or ['defaults']
        ax.bar(range(len(values)), values, color='tab:blue')
        ax.set_yscale('log')
        for i, k in enumerate(keys):          # no bar: say why (never a bar of 0)
            if not np.isfinite(values[i]):
                ax.text(i, 0.02, why.get(k) or 'failed', rotation=90, ha='center',
                        va='bottom', fontsize=8, color='tab:red',
                        transform=ax.get_xaxis_transform())
        ax.set_xticks(range(len(values)), names, rotation=45, ha='right')
        ax.set_xlabel(', '.join(g[0] for g in grid) or 'configuration')
        ax.set_ylabel(label)
        ax.grid(alpha=0.3, which='both', axis='y')
    ax.set_title(title or label, fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
