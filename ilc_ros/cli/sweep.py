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

The stages live in their own modules, re-exported here: :mod:`.sweep_grid` (the grid and the
configurations), :mod:`.sweep_tasks` (running them on Ray, resuming), :mod:`.sweep_results`
(``results.csv``, the summary figure); this module is the command line.
"""

import argparse
import os

from ilc_ros import systems
from ilc_ros.bag.trials import skipped_line
from ilc_ros.cli.common import (find_params_file, main_wrapper, node_params, parse_set,
                                read_params_file, set_by_executable, split_system,
                                table_params, UsageError)
from ilc_ros.cli.sweep_grid import (configurations, parse_grid, resolve_name,  # noqa: F401
                                    seed_params, split_values)
from ilc_ros.cli.sweep_results import (incomplete_trials, plot_summary,  # noqa: F401
                                       summary_status, summary_value, write_csv)
from ilc_ros.cli.sweep_tasks import (chunks, finished, plain, run_chunk,  # noqa: F401
                                     run_configuration, RUN_ERRORS, run_sweep, start_ray)
from ilc_ros.core.errors import IlcConfigError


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
    file_params = node_params(system, read_params_file(params_file), path=params_file)
    known = {n.executable for n in system.nodes}
    base = {exe: table_params(values) for exe, values in file_params.items() if exe in known}
    for exe, values in set_by_executable(system, parse_set(args.set)).items():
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
        missed = incomplete_trials(r)
        if missed:
            print(f'  {r["grid"]} seed {r["seed"]}: {skipped_line(missed)} (NaN figures in '
                  'results.csv)')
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
