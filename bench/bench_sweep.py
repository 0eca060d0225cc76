"""Speed-up of ilc_sweep's Ray runs over a serial loop of the same batch runs.

    python bench/bench_sweep.py [--configs 16] [--iterations 80] [--num-cpus 2]

A kuc1991 grid of --configs values of beta, each --iterations trials of the full 6 s trial
(default: the paper's 80 trials, about 2.5 s per configuration).
Measured in the same run: the serial loop (one process, one configuration after the other),
the same configurations on a plain pool of --num-cpus processes (concurrent.futures: what the
machine gives without Ray), then through :func:`ilc_ros.cli.sweep.run_sweep` on a fresh local
Ray runtime: the start-up of the runtime, the sweep with one configuration per task
(``--stack 1``) and with its default stacking (the configurations spread over the CPUs, run
together per task by the stacked batch run), and the ratios serial / sweep with and without
the start-up. The load average of the machine is printed (the 2 cores are shared).
"""

import argparse
import os
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def main():
    """Measure and print."""
    import ray
    from ilc_ros.cli import sweep
    from ilc_ros.systems import get
    from ilc_ros.systems.base import load

    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--configs', type=int, default=16)
    parser.add_argument('--iterations', type=int, default=80)
    parser.add_argument('--num-cpus', type=int, default=2)
    args = parser.parse_args()
    system = get('kuc1991')
    betas = ','.join(f'{b:.4g}' for b in np.linspace(0.2, 1.6, args.configs))
    grid = sweep.parse_grid(system, [f'beta={betas}'])
    configs = sweep.configurations(system, {}, grid, 1, args.iterations)
    run = load(system.batch)
    print(f'{len(configs)} configurations x {args.iterations} trials; load average before '
          f'{os.getloadavg()[0]:.2f}')
    t0 = time.perf_counter()
    serial = [run(c['settings'], iterations=c['iterations']) for c in configs]
    t_serial = time.perf_counter() - t0
    import concurrent.futures
    import multiprocessing
    with concurrent.futures.ProcessPoolExecutor(
            args.num_cpus, mp_context=multiprocessing.get_context('spawn')) as pool:
        list(pool.map(sweep.run_configuration, [system.batch] * args.num_cpus,
                      [configs[0]['settings']] * args.num_cpus, [1] * args.num_cpus))  # warm
        t0 = time.perf_counter()
        pooled = list(pool.map(sweep.run_configuration, [system.batch] * len(configs),
                               [c['settings'] for c in configs],
                               [c['iterations'] for c in configs]))
        t_pool = time.perf_counter() - t0
    t0 = time.perf_counter()
    sweep.start_ray(num_cpus=args.num_cpus)
    t_start = time.perf_counter() - t0
    sweeps = {}
    try:
        for label, stack in (('one configuration per task', 1), ('stacked (default)', None)):
            with tempfile.TemporaryDirectory() as out:
                t0 = time.perf_counter()
                result = sweep.run_sweep(system, configs, out, progress=False, stack=stack)
                sweeps[label] = (time.perf_counter() - t0, result)
    finally:
        ray.shutdown()
    print(f'serial loop: {t_serial:.2f} s ({t_serial / len(configs):.2f} s per configuration)')
    busy_pool = sum(r['seconds'] for r in pooled)
    print(f'plain process pool ({args.num_cpus} processes, warmed up): {t_pool:.2f} s, '
          f'speed-up {t_serial / t_pool:.2f}x; its tasks took {busy_pool:.2f} s of worker time')
    print(f'Ray runtime start-up: {t_start:.2f} s')
    for label, (t_sweep, result) in sweeps.items():
        same = all(r == s for rec, ser in zip(result['records'], serial)
                   for r, s in zip(rec['rows'], sweep.plain(ser)))
        busy = sum(r['seconds'] for r in result['records'])
        stacked = sorted({r.get('stacked', 1) for r in result['records']})
        print(f'Ray sweep on {args.num_cpus} CPUs, {label} (stacks of {stacked}): '
              f'{t_sweep:.2f} s, {busy:.2f} s of worker time; speed-up serial / sweep '
              f'{t_serial / t_sweep:.2f}x without the start-up, '
              f'{t_serial / (t_sweep + t_start):.2f}x with it (target >= 1.7x); rows identical '
              f'to the serial run: {same}')
    print(f'load average after {os.getloadavg()[0]:.2f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
