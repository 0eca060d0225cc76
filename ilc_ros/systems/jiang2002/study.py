"""ilc_visual_study: the jiang2002 tables over many seeds, run over ROS 2 and read from the bags.

    python -m ilc_ros.systems.jiang2002.study baselines [--seeds 5] [--trials 60] [--out DIR]
    python -m ilc_ros.systems.jiang2002.study fig5 [--seeds 20] [--trials 20] [--out DIR]
    python -m ilc_ros.systems.jiang2002.study prior [--seeds 5] [--trials 20] [--out DIR]

``baselines``: the paper's law, the paper's law started from the taught velocity
(``feedforward: reference``), the drift-free variant (``--robust``), true depths (ideal J), no
learning and the quadratic deadzone, each over ``--seeds`` seeds of the initial errors: mean
and range of the rms image error for t >= 1 s at trials 1, 5, 10, 20, 60. ``fig5``: the less
prior knowledge case (box 0.2, initial estimates drawn inside it), the paper's law and the
variant: per seed, the trials the singularity monitor stopped, when, the smallest |det J-hat|.
``prior``: per seed a demonstration recorded with ``ilc_teach --laser-prior`` (image noise 3
grey levels, seeded), then the paper's law with the paper's prior (28), with the laser prior,
and the less-prior-knowledge case (box 0.2, estimates drawn inside it): the laser prior's error
against the true points, trial 1, the floor, the monitor's stops. Every run is an
``ilc_experiment jiang2002`` run (its own bag under ``--out``); every number printed is
recomputed from the bags by the system's analysis.
"""

import argparse
import os

import numpy as np

VARIANT = {'feedforward': 'reference', 'learning_shift': 1, 'delta_smooth': 1e-5}
CASES = {
    'paper': {},
    'paper + feedforward': {'feedforward': 'reference'},
    'variant': VARIANT,
    'true depths': {'jacobian': 'true'},
    'no learning': {'learning_enabled': False},
    'quadratic deadzone': {'deadzone': 'quadratic'},
}
MARKS = (1, 5, 10, 20, 60)


def run_case(out, tag, plant, ctrl, domain, config):
    """Run one experiment (or reuse its bag); return the analysis of the bag."""
    from ilc_ros.cli.experiment import run_experiment
    from ilc_ros.systems.jiang2002.analysis import load_visual_bag, visual_claims
    bag = os.path.join(out, tag)
    if not os.path.exists(os.path.join(bag, 'metadata.yaml')) or \
            not os.path.exists(os.path.join(bag, 'done')):
        if os.path.exists(bag):
            import shutil
            shutil.rmtree(bag)
        ctrl = dict(ctrl, memory_path=os.path.join(bag, 'memory.npz'))
        run_experiment('jiang2002', config, bag, {'plant': plant, 'controller': ctrl}, domain,
                       progress=False)
        open(os.path.join(bag, 'done'), 'w').close()
    data = load_visual_bag(bag)
    return data, visual_claims(data)


def _stats(values):
    """Mean [min-max] of the finite values; says how many when some runs have none."""
    values = list(values)
    v = np.asarray([x for x in values if np.isfinite(x)], dtype=float)
    if not len(v):
        return '-'
    text = f'{v.mean():.3g} [{v.min():.2g}-{v.max():.2g}]'
    return text if len(v) == len(values) else f'{text} ({len(v)} of {len(values)} runs)'


def baselines(args, domain, config):
    """Print the baselines table."""
    rows = []
    for name, ctrl in CASES.items():
        per_mark = {m: [] for m in MARKS if m <= args.trials}
        stopped = 0
        for seed in range(args.seeds):
            tag = f'baseline_{name.replace(" ", "_")}_seed{seed}'
            data, claims = run_case(args.out, tag, {'n_trials': args.trials, 'seed': seed,
                                                    'max_consecutive_aborts': 0},
                                    ctrl, domain, config)
            err = dict(zip(claims.get('iterations', []), claims.get('rms_px_after', [])))
            for m in per_mark:
                per_mark[m].append(err.get(m, float('nan')))
            stopped += claims.get('stopped_trials', 0)
            print(f'  {name}, seed {seed}: ' + ', '.join(
                f'trial {m}: {err.get(m, float("nan")):.3g}' for m in per_mark), flush=True)
        rows.append((name, per_mark, stopped))
    head = '| case | ' + ' | '.join(f'trial {m}' for m in rows[0][1]) + ' | trials stopped |'
    print(f'\nrms image error, t >= 1 s (px): mean [min-max] over {args.seeds} seeds, '
          f'{args.trials} trials')
    print(head)
    print('|' + '---|' * (len(rows[0][1]) + 2))
    for name, per_mark, stopped in rows:
        print(f'| {name} | ' + ' | '.join(_stats(v) for v in per_mark.values())
              + f' | {stopped} |')


def fig5(args, domain, config):
    """Print the Fig. 5 table (box 0.2, random initial estimates)."""
    for name, ctrl in (('paper', {}), ('variant', VARIANT)):
        hits, first, dets, safe = 0, [], [], True
        for seed in range(args.seeds):
            tag = f'fig5_{name}_seed{seed}'
            data, claims = run_case(args.out, tag, {'n_trials': args.trials, 'seed': seed,
                                                    'max_consecutive_aborts': 0},
                                    dict(ctrl, box=0.2, random_prior=True, prior_seed=seed),
                                    domain, config)
            stops = claims.get('monitor_stops', [])
            hits += bool(stops)
            if stops:
                first.append(stops[0][:2])
            dets.append(claims.get('min_det', float('nan')))
            # Safe: a stopped trial is never learned from and the run goes on.
            safe &= all(t['metrics'] is None for t in data['trials'] if t.get('stop'))
            print(f'  {name}, seed {seed}: monitor stops {[(i, round(s, 2)) for i, s, _ in stops]}'
                  f', smallest |det| {claims.get("min_det", float("nan")):.3g}', flush=True)
        print(f'\nFig. 5, {name}: {hits} of {args.seeds} runs hit the monitor'
              + (f' (first stops at trials {sorted({i for i, _ in first})}, t = '
                 f'{min(t for _, t in first):.2f}-{max(t for _, t in first):.2f} s)'
                 if first else '')
              + f'; smallest |det J-hat| {np.nanmin(dets):.3g}; every stopped trial was '
              f'{"not" if safe else "SOMETIMES"} learned from\n')


def prior_table(args, domain, config):
    """Print the laser-prior table."""
    import json
    from ilc_ros.bag import open_bag
    from ilc_ros.systems.jiang2002.cli import laser_prior
    from ilc_ros.systems.jiang2002.teach import record
    cases = (('paper prior (28), box 0.05', lambda bag: {}),
             ('laser prior', laser_prior),
             ('box 0.2, estimates drawn inside it', None))
    rows = {name: [] for name, _ in cases}
    prior_err = []
    for seed in range(args.seeds):
        demo = os.path.join(args.out, f'teach_seed{seed}')
        if not os.path.exists(os.path.join(demo, 'metadata.yaml')):
            record(demo, noise=3.0, seed=seed, laser=True)
        prior_err.append(json.loads(open_bag(demo).custom_data['teach.laser_prior']))
        plant = {'n_trials': args.trials, 'seed': seed, 'max_consecutive_aborts': 0,
                 'demonstration_bag': os.path.abspath(demo)}
        for case, (name, ctrl_of) in enumerate(cases):
            ctrl = ctrl_of(demo) if ctrl_of else {'box': 0.2, 'random_prior': True,
                                                  'prior_seed': seed}
            tag = f'prior_case{case}_seed{seed}'
            _, claims = run_case(args.out, tag, plant, ctrl, domain, config)
            rows[name].append(claims)
            print(f'  seed {seed}, {name}: trial 1 {claims["rms_px_after"][0]:.3g} px, '
                  f'last {claims["last"]:.3g} px, monitor stops {len(claims["monitor_stops"])}',
                  flush=True)
    err = np.array([p['error_mm'] for p in prior_err])
    print(f'\nlaser prior over {args.seeds} seeds: error against the true points (mm) per point '
          f'mean {np.round(err.mean(0), 3).tolist()}, max {err.max():.3f}; box '
          f'{1000 * np.mean([p["box"] for p in prior_err]):.1f} mm')
    print(f'| prior | trial 1 (px) | trial {min(10, args.trials)} (px) | trial {args.trials} (px) '
          '| runs with monitor stops |')
    print('|---|---|---|---|---|')
    at = min(10, args.trials)
    for name, claims in rows.items():
        first = [c['rms_px_after'][0] for c in claims]
        mid = [dict(zip(c['iterations'], c['rms_px_after'])).get(at, np.nan) for c in claims]
        hits = sum(bool(c['monitor_stops']) for c in claims)
        print(f'| {name} | {_stats(first)} | {_stats(mid)} | '
              f'{_stats([c["last"] for c in claims])} | {hits} of {len(claims)} |')


def main(argv=None):
    """Console entry point."""
    from ilc_ros.cli.common import choose_domain_id, find_params_file, main_wrapper

    def run(argv):
        parser = argparse.ArgumentParser(prog='ilc_visual_study',
                                         description=__doc__.splitlines()[0])
        parser.add_argument('table', choices=('baselines', 'fig5', 'prior'))
        parser.add_argument('--seeds', type=int, default=None)
        parser.add_argument('--trials', type=int, default=None)
        parser.add_argument('--out', default=os.path.join('bags', 'jiang2002_study'))
        parser.add_argument('--domain-id', type=int)
        args = parser.parse_args(argv)
        args.seeds = args.seeds or (20 if args.table == 'fig5' else 5)
        args.trials = args.trials or (60 if args.table == 'baselines' else 20)
        os.makedirs(args.out, exist_ok=True)
        config = find_params_file('jiang2002.yaml')
        {'baselines': baselines, 'fig5': fig5, 'prior': prior_table}[args.table](
            args, choose_domain_id(args.domain_id), config)
        return 0
    return main_wrapper('ilc_visual_study', run, argv)


if __name__ == '__main__':
    raise SystemExit(main())
