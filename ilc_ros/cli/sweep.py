"""ilc_sweep: run a system's in-process batch experiment over a parameter grid, on Ray.

    ilc_sweep SYSTEM --grid NAME=V1,V2,... [--grid ...] [--seeds N] [--iterations N] --out DIR

Each configuration (one value per grid parameter, and a seed) runs the system's batch run
(``SystemSpec.batch``: the same core objects the ROS nodes run) with the parameter tables'
defaults, the parameter file, ``--set`` and the grid values applied. A Ray task runs one
configuration, or several at once where the system can stack them (``SystemSpec.batch_many``,
kuc1991: one numpy expression per RK4 stage for all of them, each result bit for bit the serial
one; ``--stack``). A local Ray runtime is started by default (bound to 127.0.0.1, no dashboard;
nothing to start beforehand); ``--address`` uses an existing cluster (whose nodes have ilc_ros
installed).

Results: ``DIR/configs/<key>.json`` per finished configuration (written atomically as it
finishes), ``DIR/results.csv`` (one row per configuration and iteration, every figure of the
batch run, i.e. every per-iteration figure the analysis tabulates; a failed configuration is one
row with its error) and ``DIR/summary.png``. Running the same command again resumes: the
configurations already in ``DIR/configs`` are not recomputed (``--retry-failed`` reruns the
failed ones).

Grid names are parameter names of the system's nodes, ``NODE.PARAM`` (``controller.beta``) or
just ``PARAM`` where one node has it; each value is YAML (``0.5``, ``[0.5,0.5,0.5]``, ``pd_q``),
and a number given for a per-joint list parameter is used for every joint. Every value is
checked against the parameter tables before anything runs.
"""

import argparse
import csv
import hashlib
import itertools
import json
import os
import sys
import time

from ilc_ros import systems
from ilc_ros.cli.common import (find_params_file, main_wrapper, parse_set, read_params_file,
                                split_system, UsageError)
from ilc_ros.core.errors import IlcConfigError, IlcError
from ilc_ros.core.params import check_value
from ilc_ros.systems.base import load

#: Errors a configuration may raise that make it a failed row (not a crashed sweep).
RUN_ERRORS = (IlcError, ValueError, ArithmeticError, FloatingPointError, KeyError, IndexError,
              TypeError, RuntimeError, MemoryError, OSError)


# ---------------------------------------------------------------------------- the grid
def split_values(text):
    """Split ``v1,v2,...`` at the commas outside brackets (``[1,2],[3,4]`` is two values)."""
    out, depth, cur = [], 0, ''
    for ch in text:
        if ch in '[{':
            depth += 1
        elif ch in ']}':
            depth -= 1
        if ch == ',' and depth == 0:
            out.append(cur)
            cur = ''
        else:
            cur += ch
    out.append(cur)
    return [v.strip() for v in out]


def resolve_name(system, name):
    """Return ``(executable, param)`` of a grid name (``NODE.PARAM`` or a unique ``PARAM``)."""
    node, dot, param = name.rpartition('.')
    if dot:
        spec = next((n for n in system.nodes if node in (n.role, n.executable)), None)
        if spec is None:
            raise UsageError(f'--grid {name}: system {system.name} has no node {node!r}; its '
                             f'nodes: {", ".join(n.role for n in system.nodes)}')
        if param not in {s.name for s in spec.table}:
            raise UsageError(f'--grid {name}: {spec.executable} has no parameter {param!r}')
        return spec.executable, param
    owners = [n for n in system.nodes if name in {s.name for s in n.table}]
    if not owners:
        raise UsageError(f'--grid {name}: no node of {system.name} has a parameter {name!r}')
    if len(owners) > 1:
        raise UsageError(f'--grid {name}: several nodes have it '
                         f'({", ".join(n.role for n in owners)}); name one, e.g. '
                         f'{owners[0].role}.{name}')
    return owners[0].executable, name


def parse_grid(system, items):
    """``--grid`` items -> list of ``(label, executable, param, [values])`` (values checked)."""
    import yaml
    out = []
    for item in items:
        name, sep, text = item.partition('=')
        if not sep or not name or not text:
            raise UsageError(f'--grid {item!r}: expected NAME=V1,V2,..., e.g. beta=0.3,0.6')
        exe, param = resolve_name(system, name.strip())
        spec = next(s for n in system.nodes if n.executable == exe for s in n.table
                    if s.name == param)
        values = []
        for raw in split_values(text):
            try:
                value = yaml.safe_load(raw)
            except yaml.YAMLError as exc:
                raise UsageError(f'--grid {name}: {raw!r} is not YAML: {exc}') from None
            if isinstance(spec.default, list) and isinstance(value, (int, float)) \
                    and not isinstance(value, bool):
                value = [float(value) if isinstance(spec.default[0], float) else value] \
                    * len(spec.default)
            if isinstance(spec.default, float) and isinstance(value, int) \
                    and not isinstance(value, bool):
                value = float(value)
            reason = check_value(spec, value)     # its row; combinations: configurations()
            if reason:
                raise UsageError(f'--grid {name}: {exe}: {reason}')
            values.append(value)
        if len(values) != len({json.dumps(v) for v in values}):
            raise UsageError(f'--grid {name}: a value is repeated')
        out.append((name.strip(), exe, param, values))
    if len({(exe, param) for _, exe, param, _ in out}) != len(out):
        raise UsageError('--grid: a parameter is given twice')
    return out


def seed_params(system):
    """Return ``[(executable, 'seed')]`` of the nodes that have a ``seed`` parameter."""
    return [(n.executable, 'seed') for n in system.nodes if 'seed' in {s.name for s in n.table}]


def configurations(system, base, grid, seeds, iterations):
    """Return every configuration: dicts with key, index, grid values, seed, settings."""
    seeded = seed_params(system)
    if seeds > 1 and not seeded:
        raise UsageError(f'--seeds {seeds}: system {system.name} has no seed parameter (its '
                         'batch run is deterministic); use --seeds 1')
    out = []
    combos = itertools.product(*[values for *_, values in grid]) if grid else [()]
    for combo in combos:
        for seed in range(seeds):
            over = {exe: dict(values) for exe, values in base.items()}
            for (_, exe, param, _), value in zip(grid, combo):
                over.setdefault(exe, {})[param] = value
            if seeds > 1:
                defaults = system.defaults()
                for exe, param in seeded:
                    first = over.get(exe, {}).get(param, defaults[exe][param])
                    over.setdefault(exe, {})[param] = first + seed
            try:
                settings = system.settings(over)
            except IlcConfigError as exc:
                raise UsageError(str(exc)) from None
            ident = json.dumps({'system': system.name, 'settings': settings,
                                'iterations': iterations}, sort_keys=True)
            out.append({'key': hashlib.sha256(ident.encode()).hexdigest()[:16],
                        'index': len(out),
                        'grid': {label: value for (label, *_), value in zip(grid, combo)},
                        'seed': seed, 'settings': settings, 'iterations': iterations})
    return out


# ---------------------------------------------------------------------------- running
def plain(value):
    """Convert figures to JSON values (ndarrays to lists, numpy scalars to numbers)."""
    import numpy as np
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return plain(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (bool, int, float, str)) or value is None:
        return value
    return str(value)


def run_configuration(batch, settings, iterations):
    """Run one configuration in this process; returns the outcome dict (never raises).

    ``{'status': 'ok', 'rows': [figures per iteration], 'seconds': s}`` or
    ``{'status': 'error', 'error': text, 'seconds': s}``.
    """
    t0 = time.perf_counter()
    try:
        rows = load(batch)(settings, iterations=iterations)
        return {'status': 'ok', 'rows': plain(rows), 'seconds': time.perf_counter() - t0}
    except RUN_ERRORS as exc:
        return {'status': 'error', 'error': f'{type(exc).__name__}: {exc}',
                'seconds': time.perf_counter() - t0}


def run_chunk(batch, batch_many, settings_list, iterations):
    """Run several configurations in this process; one outcome dict each (never raises).

    With ``batch_many`` (the system's stacked run) they run together, else (or if the stacked
    run fails: then each failure is its own configuration's row) one by one. Each outcome says
    how many configurations ran together (``stacked``; its ``seconds`` are its share).
    """
    if batch_many and len(settings_list) > 1:
        t0 = time.perf_counter()
        try:
            results = load(batch_many)(settings_list, iterations=iterations)
        except RUN_ERRORS:
            pass
        else:
            seconds = (time.perf_counter() - t0) / len(settings_list)
            return [{'status': 'ok', 'rows': plain(rows), 'seconds': seconds,
                     'stacked': len(settings_list)} for rows in results]
    return [dict(run_configuration(batch, s, iterations), stacked=1) for s in settings_list]


def chunks(todo, size):
    """Split ``todo`` into runs of at most ``size`` configurations of one iteration count."""
    out = []
    for c in todo:
        if out and len(out[-1]) < size and out[-1][0]['iterations'] == c['iterations']:
            out[-1].append(c)
        else:
            out.append([c])
    return out


def start_ray(address=None, num_cpus=None):
    """Connect to Ray: a new local runtime on 127.0.0.1 (default) or the cluster at ``address``.

    Returns whether this call started it (then the caller shuts it down).
    """
    import ray
    if ray.is_initialized():
        return False
    os.environ.setdefault('RAY_USAGE_STATS_ENABLED', '0')
    # One BLAS thread per task: the tasks are the parallelism.
    runtime_env = {'env_vars': {'OMP_NUM_THREADS': '1', 'OPENBLAS_NUM_THREADS': '1',
                                'MKL_NUM_THREADS': '1'}}
    if address:
        ray.init(address=address, runtime_env=runtime_env, log_to_driver=False,
                 configure_logging=False)
    else:
        here = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
        path = os.pathsep.join(p for p in (here, os.environ.get('PYTHONPATH', '')) if p)
        runtime_env['env_vars']['PYTHONPATH'] = path
        ray.init(address='local', num_cpus=num_cpus, include_dashboard=False,
                 _node_ip_address='127.0.0.1', runtime_env=runtime_env, log_to_driver=False,
                 configure_logging=False)
    return True


def _write_json(path, doc):
    tmp = f'{path}.tmp-{os.getpid()}'
    with open(tmp, 'w', encoding='utf-8') as f:
        json.dump(doc, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def finished(out_dir):
    """Return ``{key: record}`` of the configurations already in ``out_dir/configs``."""
    folder = os.path.join(out_dir, 'configs')
    done = {}
    if not os.path.isdir(folder):
        return done
    for name in sorted(os.listdir(folder)):
        if not name.endswith('.json'):
            continue
        try:
            with open(os.path.join(folder, name), encoding='utf-8') as f:
                doc = json.load(f)
        except (OSError, ValueError):
            continue                      # a torn file from a kill: computed again
        done[doc['key']] = doc
    return done


def run_sweep(system, configs, out_dir, address=None, num_cpus=None, progress=True,
              retry_failed=False, batch=None, out=print, stack=None):
    """Run the configurations not yet in ``out_dir`` on Ray; write every result.

    Parameters
    ----------
    system : SystemSpec
        The system whose batch run is swept.
    configs : list of dict
        From :func:`configurations`.
    out_dir : str
        Output folder (created).
    address : str, optional
        An existing Ray cluster; default: a local runtime (or the one already initialised).
    num_cpus : int, optional
        CPUs of the local runtime (default: all).
    progress : bool
        Show a progress bar over the configurations.
    retry_failed : bool
        Run the configurations that failed in an earlier sweep again.
    batch : str, optional
        ``'module:function'`` to run instead of the system's batch run (tests); then one
        configuration runs at a time.
    stack : int, optional
        Configurations per Ray task, run together by the system's stacked batch run
        (``SystemSpec.batch_many``); default: the configurations spread evenly over the CPUs,
        at most 16 per task; 1: one at a time.
    out : callable
        Where the messages go (``print``).

    Returns
    -------
    dict
        ``{'computed': n, 'reused': m, 'failed': k, 'seconds': wall time of the runs}``.
    """
    import ray
    os.makedirs(os.path.join(out_dir, 'configs'), exist_ok=True)
    batch_many = None if batch else system.batch_many
    batch = batch or system.batch
    done = finished(out_dir)
    todo = [c for c in configs if c['key'] not in done
            or (retry_failed and done[c['key']]['status'] != 'ok')]
    reused = len(configs) - len(todo)
    if reused:
        out(f'ilc_sweep: {reused} of {len(configs)} configurations already in {out_dir}; '
            f'running {len(todo)}')
    started = start_ray(address, num_cpus) if todo else False
    bar = None
    t0 = time.perf_counter()
    try:
        if todo:
            if stack is None:
                cpus = max(1, int(ray.cluster_resources().get('CPU', 1)))
                stack = min(16, -(-len(todo) // cpus)) if batch_many else 1
            remote = ray.remote(num_cpus=1, max_retries=0)(run_chunk)
            pending = {remote.remote(batch, batch_many, [c['settings'] for c in chunk],
                                     chunk[0]['iterations']): chunk
                       for chunk in chunks(todo, max(1, int(stack)))}
            if progress:
                from tqdm import tqdm
                bar = tqdm(total=len(configs), initial=reused, unit='config',
                           dynamic_ncols=True, file=sys.stderr)
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1)
                for ref in ready:
                    chunk = pending.pop(ref)
                    try:
                        outcomes = ray.get(ref)
                    except ray.exceptions.RayError as exc:      # the worker died
                        outcomes = [{'status': 'error', 'error': f'{type(exc).__name__}: {exc}',
                                     'seconds': float('nan')}] * len(chunk)
                    for config, outcome in zip(chunk, outcomes):
                        record = {k: config[k] for k in ('key', 'index', 'grid', 'seed',
                                                         'iterations')}
                        record['overrides'] = config['settings']
                        record.update(outcome)
                        _write_json(os.path.join(out_dir, 'configs', f'{config["key"]}.json'),
                                    record)
                        done[config['key']] = record
                    if bar is not None:
                        bar.update(len(chunk))
                        last = outcome.get('error') or f'{outcome["seconds"]:.1f} s each'
                        bar.set_postfix_str(f'{config["grid"]} seed {config["seed"]}: '
                                            f'{outcome["status"]} ({last})'[:80])
    finally:
        if bar is not None:
            bar.close()
        if started:
            ray.shutdown()
    seconds = time.perf_counter() - t0
    records = [done[c['key']] for c in configs]
    write_csv(records, os.path.join(out_dir, 'results.csv'))
    failed = sum(r['status'] != 'ok' for r in records)
    return {'computed': len(todo), 'reused': reused, 'failed': failed, 'seconds': seconds,
            'records': records}


# ---------------------------------------------------------------------------- outputs
def _columns(name, value):
    """Flatten a figure: a number -> one column; a list of numbers -> name_1..name_n."""
    if isinstance(value, list) and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                       for v in value):
        return [(f'{name}_{i + 1}', v) for i, v in enumerate(value)]
    if isinstance(value, (list, dict)):
        return [(name, json.dumps(value))]
    return [(name, value)]


def _cell(value):
    if isinstance(value, float):
        return repr(value)
    if value is None:
        return ''
    if isinstance(value, (list, dict)):
        return json.dumps(value)
    return str(value)


def write_csv(records, path):
    """One row per configuration and iteration (a failed configuration: one row, its error)."""
    grid_names = list(dict.fromkeys(k for r in records for k in r['grid']))
    head = ['config', 'index', *grid_names, 'seed', 'status', 'error', 'seconds', 'stacked',
            'iteration']
    figure_cols, rows = [], []
    for r in sorted(records, key=lambda r: r['index']):
        base = {'config': r['key'], 'index': r['index'], 'seed': r['seed'],
                'status': r['status'], 'error': r.get('error', ''),
                'seconds': r.get('seconds'), 'stacked': r.get('stacked', 1), **r['grid']}
        if r['status'] != 'ok' or not r.get('rows'):
            rows.append(base)
            continue
        for figures in r['rows']:
            row = dict(base)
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


def summary_value(record, figure, iteration):
    """Return the max over channels of ``figure(iteration) / figure(1)`` (NaN if missing)."""
    import numpy as np
    if record['status'] != 'ok':
        return float('nan')
    rows = {r.get('iteration', i + 1): r for i, r in enumerate(record['rows'])}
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
    by_combo = {}
    for r in records:
        key = tuple(json.dumps(r['grid'][g[0]]) for g in grid)
        by_combo.setdefault(key, []).append(summary_value(r, figure, iteration))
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
                text = 'failed' if not np.isfinite(Z[i, j]) else f'{100 * Z[i, j]:.3g}%'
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
        ax.set_xticks(range(len(values)), names, rotation=45, ha='right')
        ax.set_xlabel(', '.join(g[0] for g in grid) or 'configuration')
        ax.set_ylabel(label)
        ax.grid(alpha=0.3, which='both', axis='y')
    ax.set_title(title or label, fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# ---------------------------------------------------------------------------- command line
def build_parser():
    """Return the argument parser of ``ilc_sweep``."""
    p = argparse.ArgumentParser(prog='ilc_sweep', usage='ilc_sweep SYSTEM --grid NAME=V1,V2 '
                                '[--grid ...] [options] --out DIR',
                                description=__doc__.splitlines()[0].split(': ', 1)[1])
    p.add_argument('--grid', action='append', default=[], metavar='NAME=V1,V2,...',
                   help='a parameter and its values (NAME: NODE.PARAM or PARAM; values YAML); '
                   'repeat for a product grid')
    p.add_argument('--seeds', type=int, default=1, metavar='N',
                   help="runs per grid point with seeds 0..N-1 of the nodes' seed parameter "
                   '(default 1)')
    p.add_argument('--iterations', type=int, metavar='N',
                   help="trials per configuration (default: the parameter file's n_trials)")
    p.add_argument('--out', required=True, metavar='DIR', help='output folder (resumed if it '
                   'holds an earlier run of the same configurations)')
    p.add_argument('--params', metavar='YAML', help='parameter file (default: '
                   'config/<system>.yaml, else the installed copy)')
    p.add_argument('--set', action='append', default=[], metavar='NODE.PARAM=VALUE',
                   help='a fixed override for every configuration (YAML value)')
    p.add_argument('--address', metavar='ADDR', help='an existing Ray cluster (e.g. '
                   'ray://host:10001 or auto); default: a local runtime on 127.0.0.1')
    p.add_argument('--num-cpus', type=int, metavar='N',
                   help='CPUs of the local Ray runtime (default: all)')
    p.add_argument('--stack', type=int, metavar='N',
                   help='configurations per Ray task, run together where the system can stack '
                   'them (kuc1991); default: spread evenly over the CPUs, at most 16; 1: one at '
                   'a time')
    p.add_argument('--retry-failed', action='store_true',
                   help='run the failed configurations of an earlier sweep again')
    p.add_argument('--summary', default='rms_e', metavar='FIGURE',
                   help='figure of the summary plot (default rms_e)')
    p.add_argument('--summary-iteration', type=int, metavar='K',
                   help='iteration of the summary plot (default min(30, iterations))')
    p.add_argument('--no-figure', action='store_true', help='no summary figure')
    p.add_argument('--no-progress', action='store_true', help='no progress bar')
    return p


def _main(argv):
    name, rest = split_system(argv)
    system = systems.get(name)
    args = build_parser().parse_args(rest)
    if args.seeds < 1:
        raise UsageError(f'--seeds must be >= 1; got {args.seeds}')
    if args.stack is not None and args.stack < 1:
        raise UsageError(f'--stack must be >= 1; got {args.stack}')
    params_file = args.params or find_params_file(system.config_file, system)
    file_params = read_params_file(params_file)
    known = {n.executable for n in system.nodes}
    base = {exe: {k: v for k, v in values.items() if k != 'use_sim_time'}
            for exe, values in file_params.items() if exe in known}
    for who, values in parse_set(args.set).items():
        exe = next((n.executable for n in system.nodes if who in (n.role, n.executable)), None)
        if exe is None:
            raise UsageError(f'--set: system {system.name} has no node {who!r}')
        base.setdefault(exe, {}).update(values)
    plant = system.node('plant').executable
    if args.iterations is not None:
        if args.iterations < 1:
            raise UsageError(f'--iterations must be >= 1; got {args.iterations}')
        base.setdefault(plant, {})['n_trials'] = args.iterations
    grid = parse_grid(system, args.grid)
    try:
        iterations = system.settings(base)[plant]['n_trials']
    except IlcConfigError as exc:
        raise UsageError(str(exc)) from None
    configs = configurations(system, base, grid, args.seeds, iterations)
    where = args.address or 'a local Ray runtime (127.0.0.1)'
    print(f'ilc_sweep: {system.name}, {len(configs)} configurations x {iterations} '
          f'iterations on {where}; results in {args.out}', flush=True)
    result = run_sweep(system, configs, args.out, address=args.address,
                       num_cpus=args.num_cpus, progress=not args.no_progress,
                       retry_failed=args.retry_failed, stack=args.stack)
    print(f'ilc_sweep: {result["computed"]} computed ({result["seconds"]:.1f} s), '
          f'{result["reused"]} reused, {result["failed"]} failed; table '
          f'{os.path.join(args.out, "results.csv")}')
    for r in result['records']:
        if r['status'] != 'ok':
            print(f'  failed: {r["grid"]} seed {r["seed"]}: {r["error"]}')
    if not args.no_figure:
        k = args.summary_iteration or min(30, iterations)
        path = plot_summary(result['records'], grid, args.summary, k,
                            os.path.join(args.out, 'summary.png'),
                            title=f'{system.name}: {args.summary} at iteration {k} / '
                            'iteration 1 (max over joints, mean over seeds)')
        print(f'ilc_sweep: figure {path}')
    return 0 if result['failed'] < len(configs) else 2


def main(argv=None):
    """Console script ``ilc_sweep``."""
    return main_wrapper('ilc_sweep', _main, argv)


if __name__ == '__main__':
    raise SystemExit(main())
