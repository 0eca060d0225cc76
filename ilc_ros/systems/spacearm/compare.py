"""spacearm_compare: the three controllers over ROS, one bag each, and their comparison table.

    spacearm_compare [--iterations 20] [--out DIR] [--domain-id D] [--params YAML]
    spacearm_compare --bags BAG [BAG ...] [--out DIR]        (compare recorded bags only)

(also ``python -m ilc_ros.systems.spacearm.compare``). For each of ``adaptive``,
``computed_torque`` and ``ilc`` it runs ``ilc_experiment spacearm --controller C --iterations
N`` (plant and controller as separate processes over DDS, recorded; ``DIR/<controller>``), then
analyses every bag (``ilc_analyze``: its table, claims, CSV and figure beside it) and writes
``DIR/compare.md`` (the README's table), ``DIR/compare.csv`` and ``DIR/compare.png`` (errors per
trial of the three). Every number comes from the bags. On a shared machine run it under
``nice -n 10``; 20 trials of 8 s each take a few minutes per controller.
"""

import argparse
import os
import sys
import time

import numpy as np

from ilc_ros.systems.spacearm.core.batch import CONTROLLERS

PICKS = (1, 2, 5, 10, 20)


def run_bags(out, iterations, domain_id, params_file, progress=True, controllers=CONTROLLERS):
    """Run ``ilc_experiment`` for each controller; return ``{controller: bag folder}``."""
    from ilc_ros.cli.experiment import run_experiment
    from ilc_ros.systems import get
    system = get('spacearm')
    bags = {}
    for controller in controllers:
        bag = os.path.join(out, controller)
        overrides = {'plant': {'n_trials': int(iterations)},
                     'controller': {'controller': controller,
                                    'memory_path': os.path.join(bag, 'memory.npz')}}
        t0 = time.monotonic()
        print(f'spacearm_compare: {controller}, {iterations} trials over ROS '
              f'(ROS_DOMAIN_ID={domain_id}) -> {bag}', flush=True)
        bag, status = run_experiment(system, params_file, bag, overrides, domain_id,
                                     progress=progress)
        print(f'  {status.get("message")}: {status.get("complete", 0)} complete, '
              f'{status.get("aborted", 0)} aborted, {time.monotonic() - t0:.0f} s', flush=True)
        bags[controller] = bag
    return bags


def summarize(data, claims):
    """Return one row of the comparison: the numbers of one bag (one controller)."""
    by_it = {t.iteration: t for t in data.learned()}
    form = data.controller_settings.get('formulation', 'reduced')
    label = data.controller if data.controller == 'ilc' or form == 'reduced' \
        else f'{data.controller} ({form})'
    row = {'controller': label, 'bag': data.path, 'learned': claims.get('learned', 0),
           'trials': claims.get('trials', 0), 'stopped': claims.get('stopped', 0)}
    last = max(by_it) if by_it else None
    for it in sorted(set(PICKS) | ({last} if last else set())):
        if it in by_it:
            row[f'rms_arm_{it}'] = by_it[it].tracking['rms_arm_error_total']
            row[f'rms_att_{it}'] = by_it[it].tracking['rms_attitude_error']
    row['last'] = last
    for key in ('peak_wheel_speed', 'peak_wheel_torque', 'peak_arm_torque', 'bounded_all',
                'theta_excess_max', 'model_torque_error_first', 'model_torque_error_last',
                'theta_error_first', 'theta_error_last', 'V_rise_ratio_max', 'drifts_up',
                'best_iteration', 'rms_arm_best', 'saturated_trials', 'saturated_samples_max'):
        if key in claims:
            row[key] = claims[key]
    if 'kuc' in claims:
        row['kuc_holds'] = claims['kuc']['holds']
        row['kuc_l_a'] = claims['kuc']['l_a']
    return row


def _g(value, spec='.3e'):
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return '-'
    if isinstance(value, bool):
        return 'yes' if value else 'no'
    return format(value, spec)


def markdown(rows, iterations):
    """Return the comparison table (markdown)."""
    picks = [p for p in PICKS if p <= iterations]
    if iterations not in picks:
        picks.append(iterations)
    head = (['controller'] + [f'rms arm err, trial {p} (rad)' for p in picks]
            + ['rms attitude err, trial 1 -> last (rad)', 'peak wheel speed (rad/s)',
               'peak wheel torque (N m)', 'model torque error, trial 1 -> last',
               'estimates bounded'])
    lines = ['| ' + ' | '.join(head) + ' |', '|' + '---|' * len(head)]
    for r in rows:
        cells = [f'`{r["controller"]}`'] + [_g(r.get(f'rms_arm_{p}')) for p in picks]
        last = r.get('last')
        cells.append(f'{_g(r.get("rms_att_1"))} -> {_g(r.get(f"rms_att_{last}"))}')
        cells += [_g(r.get('peak_wheel_speed'), '.1f'), _g(r.get('peak_wheel_torque'), '.2f')]
        if 'model_torque_error_first' in r:
            cells.append(f'{_g(r["model_torque_error_first"], ".4f")} -> '
                         f'{_g(r["model_torque_error_last"], ".4f")}')
            cells.append(_g(r.get('bounded_all')))
        else:
            cells += ['-', '-']
        lines.append('| ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines)


def shape(rows):
    """Return the issue's expected shape, measured on these bags (list of lines)."""
    by = {r['controller']: r for r in rows}
    out = []
    ad, ct, ilc = by.get('adaptive'), by.get('computed_torque'), by.get('ilc')
    if ad and ct and 'rms_arm_1' in ad and 'rms_arm_1' in ct:
        ratio = ct['rms_arm_1'] / ad['rms_arm_1']
        size = ('an order of magnitude or more' if ratio >= 10
                else 'less than an order of magnitude')
        out.append(f'- fixed wrong model (computed_torque) vs the adaptive law, trial 1: rms arm '
                   f'error {ct["rms_arm_1"]:.3e} vs {ad["rms_arm_1"]:.3e} rad, {ratio:.2f}x '
                   f'({size}); attitude {ct["rms_att_1"]:.3e} vs {ad["rms_att_1"]:.3e} rad '
                   f'({ct["rms_att_1"] / ad["rms_att_1"]:.2f}x)')
    if ad and ad.get('last') and f'rms_arm_{ad["last"]}' in ad:
        last = ad['last']
        gain = ad[f'rms_arm_{last}'] / ad['rms_arm_1']
        out.append(
            f'- adaptive over {last} trials: rms arm error x{gain:.3g} (trial {last} vs 1), '
            f'estimates bounded in every trial: '
            f'{_g(ad.get("bounded_all"))} (largest excess {_g(ad.get("theta_excess_max"), ".3g")}'
            f' group scales), parameter error {_g(ad.get("theta_error_first"), ".3f")} -> '
            f'{_g(ad.get("theta_error_last"), ".3f")} (not converging to the truth while the '
            f'model torque error along the trajectory falls '
            f'{_g(ad.get("model_torque_error_first"), ".4f")} -> '
            f'{_g(ad.get("model_torque_error_last"), ".4f")}), largest one-sample V rise '
            f'{_g(ad.get("V_rise_ratio_max"), ".1e")} of V_max')
    if ilc and ilc.get('last'):
        last = ilc['last']
        out.append(
            f"- ilc (PUMA gain pattern): Kuc's sufficient conditions on the true plant "
            f'{"hold" if ilc.get("kuc_holds") else "do not hold"} (l_a = '
            f'{_g(ilc.get("kuc_l_a"), ".4g")}); rms arm error {_g(ilc.get("rms_arm_1"))} -> '
            f'best {_g(ilc.get("rms_arm_best"))} at trial {ilc.get("best_iteration")} -> '
            f'{_g(ilc.get(f"rms_arm_{last}"))} at trial {last}: '
            + ('drifts up after its best trial' if ilc.get('drifts_up') else 'no drift up')
            + f'; the plant clipped a torque in {ilc.get("saturated_trials", "?")} of '
            f'{ilc.get("trials", "?")} trials (up to {ilc.get("saturated_samples_max", "?")} '
            'samples of a trial)')
    return out


def write_csv(rows, path):
    """Write all numbers of the comparison, one row per controller."""
    keys = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    with open(path, 'w', encoding='utf-8') as f:
        f.write(','.join(keys) + '\n')
        for r in rows:
            f.write(','.join('' if r.get(k) is None else str(r.get(k)) for k in keys) + '\n')


def plot(datas, path):
    """Draw the rms arm and attitude errors per trial of every bag on one figure."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    fig, axes = plt.subplots(1, 2, figsize=(13, 4.8), constrained_layout=True)
    for data in datas:
        for ax, key in zip(axes, ('rms_arm_error_total', 'rms_attitude_error')):
            it, v = data.series(key, 'tracking')
            ax.semilogy(it, v, 'o-', ms=3, label=data.controller)
    for ax, what in zip(axes, ('rms arm joint tracking error (rad)',
                               'rms base attitude error (rad)')):
        ax.set_title(what, fontsize=11)
        ax.set_xlabel('trial (iteration)')
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(alpha=0.3, which='both')
        ax.legend(fontsize=9)
    fig.suptitle('space manipulator: adaptive vs computed torque vs ILC (from the ROS bags)',
                 fontsize=12)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def compare(bags, out, iterations=None, figures=True, echo=print):
    """Analyse the bags and write the comparison; returns ``(rows, markdown text)``."""
    from ilc_ros.systems import get
    from ilc_ros.systems.spacearm import analysis
    system = get('spacearm')
    datas, rows = [], []
    for bag in bags:
        from ilc_ros.cli.analyze import analyse
        lines = []
        data = analyse(system, bag, figure=figures, out=lines.append)
        c = analysis.claims(data)
        datas.append(data)
        rows.append(summarize(data, c))
        echo(f'\n== {data.controller}: {bag}')
        echo('\n'.join(line for line in lines if not line.startswith('figure:')))
    order = {c: i for i, c in enumerate(CONTROLLERS + ('adaptive (measured_base)',))}
    pairs = sorted(zip(rows, datas), key=lambda p: order.get(p[0]['controller'], 99))
    rows, datas = [p[0] for p in pairs], [p[1] for p in pairs]
    n = iterations or max((r.get('last') or 0) for r in rows)
    text = markdown(rows, n) + '\n\n' + '\n'.join(shape(rows)) + '\n'
    os.makedirs(out, exist_ok=True)
    with open(os.path.join(out, 'compare.md'), 'w', encoding='utf-8') as f:
        f.write(text)
    write_csv(rows, os.path.join(out, 'compare.csv'))
    if figures:
        plot(datas, os.path.join(out, 'compare.png'))
    echo('\n' + text)
    echo(f'written: {os.path.join(out, "compare.md")}, compare.csv'
         + (', compare.png' if figures else ''))
    return rows, text


def _main(argv):
    parser = argparse.ArgumentParser(prog='spacearm_compare', description=__doc__.splitlines()[0])
    parser.add_argument('--iterations', type=int, default=20, metavar='N',
                        help='trials per controller (default 20)')
    parser.add_argument('--out', metavar='DIR', help='output folder (default '
                        'bags/<date>-<time>_spacearm_compare); one bag per controller in it')
    parser.add_argument('--domain-id', type=int, metavar='ID',
                        help='ROS_DOMAIN_ID (default: $ROS_DOMAIN_ID, else a random 1..101)')
    parser.add_argument('--params', metavar='YAML', help='parameter file (default '
                        'config/spacearm.yaml)')
    parser.add_argument('--controllers', nargs='+', choices=CONTROLLERS, default=CONTROLLERS,
                        help='which controllers to run (default: all three)')
    parser.add_argument('--bags', nargs='+', metavar='BAG',
                        help='compare these recorded bags instead of running new ones')
    parser.add_argument('--no-progress', action='store_true')
    parser.add_argument('--no-figure', action='store_true')
    args = parser.parse_args(argv)
    from ilc_ros.cli.common import choose_domain_id, find_params_file, UsageError
    if args.iterations < 1:
        raise UsageError(f'--iterations must be >= 1; got {args.iterations}')
    out = args.out or os.path.join('bags', f'{time.strftime("%Y%m%d-%H%M%S")}_spacearm_compare')
    if args.bags:
        bags = args.bags
        iterations = None
    else:
        if os.path.exists(out) and os.listdir(out):
            raise UsageError(f'output folder {out} exists and is not empty')
        params = args.params or find_params_file('spacearm.yaml')
        bags = list(run_bags(out, args.iterations, choose_domain_id(args.domain_id), params,
                             progress=not args.no_progress,
                             controllers=tuple(args.controllers)).values())
        iterations = args.iterations
    compare(bags, out, iterations, figures=not args.no_figure)
    return 0


def main(argv=None):
    """Console script ``spacearm_compare``."""
    from ilc_ros.cli.common import main_wrapper
    return main_wrapper('spacearm_compare', _main, argv)


if __name__ == '__main__':
    raise SystemExit(main(sys.argv[1:]))
