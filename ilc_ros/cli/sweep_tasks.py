"""ilc_sweep, stage 2: running the configurations, on Ray, resumably.

A Ray task runs one configuration, or several at once where the system can stack them
(``SystemSpec.batch_many``); a configuration that raises is an outcome with its error, never a
crashed sweep. Each finished configuration is written to ``DIR/configs/<key>.json``
atomically as it finishes, so running the same sweep again resumes.
"""

import json
import os
import sys
import time

from ilc_ros.cli.sweep_results import write_csv
from ilc_ros.core.errors import IlcError
from ilc_ros.systems.base import load

#: Errors a configuration may raise that make it a failed row (not a crashed sweep).
RUN_ERRORS = (IlcError, ValueError, ArithmeticError, FloatingPointError, KeyError, IndexError,
              TypeError, RuntimeError, MemoryError, OSError)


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
