"""The arm learning on a robot without the trial protocol, against the lockstep run (issue 16).

    python bench/bench_external.py [--robot puma560] [--trials 10] [--rates 250,1000]
                                   [--laws kuc,pd_q,norm_optimal] [--out DIR]

For each rate (the simulated ros2_control robot free-running on the wall clock at that rate; the
controller's period and the trial grid 1/rate) and each law: ``ilc_experiment arm --external
--simulate-robot`` (effort commands), and the lockstep run of the same robot, trajectory and
dt (``ilc_experiment arm``: the trial protocol). Then the JTC route (``--external jtc``), whose
first trial is the error of the trajectory without learning. Prints per run the rms tracking
error of each trial relative to the first (the worst joint), whether trial 8 is <= 0.05 of trial
1, and the timing the controller saw: the robot's period p50/p99, the arrival delay p50/p99,
late and missing grid points, late controller ticks. Every figure comes from the bags.
"""

import argparse
import os
import subprocess
import sys
import tempfile

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


def run(args, bag):
    """Run ``ilc_experiment arm ARGS --bag BAG``; return its exit code and last line."""
    cmd = [sys.executable, '-m', 'ilc_ros.cli.experiment', 'arm', *args, '--bag', bag,
           '--no-progress', '--no-figure']
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=1800)
    lines = [ln for ln in out.stdout.splitlines() if ln.strip()]
    return out.returncode, (lines[-1] if lines else out.stderr.strip().splitlines()[-1:])


def figures(bag):
    """Per-trial worst-joint rms e, and the timing values of the trial statuses."""
    from ilc_ros.bag.trials import load_trials
    from ilc_ros.systems import get
    system = get('arm')
    trials = load_trials(bag, sample_topic=system.sample_topics).trials
    rms = [max(t.figures['rms_e']) if t.figures else float('nan') for t in trials]
    timing = [t.status_values for t in trials]
    return np.array(rms), timing


def pct(values, key):
    vals = [v.get(key) for v in values if isinstance(v.get(key), (int, float))]
    return float(np.nanmedian(vals)) if vals else float('nan')


def main(argv=None):
    """Run the study; print the table."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--robot', default='puma560')
    p.add_argument('--trials', type=int, default=10)
    p.add_argument('--rates', default='250,1000')
    p.add_argument('--laws', default='kuc,pd_q,norm_optimal')
    p.add_argument('--out', default=None)
    p.add_argument('--from-bags', metavar='DIR',
                   help='print the table of an earlier run from its bags (runs nothing)')
    a = p.parse_args(argv)
    if a.from_bags:
        for name in sorted(os.listdir(a.from_bags)):
            bag = os.path.join(a.from_bags, name)
            report(name, '-', bag, not name.startswith('lockstep'), name.startswith('jtc'))
        return 0
    if a.out and os.path.isdir(a.out) and os.listdir(a.out):
        print(f'--out {a.out} is not empty (bags of an earlier run?): give a new folder, or '
              f'print its table with --from-bags {a.out}', file=sys.stderr)
        return 2
    out = a.out or tempfile.mkdtemp(prefix='bench_external-')
    print(f'robot {a.robot}, {a.trials} trials per run, bags in {out}', flush=True)
    print(f'{"run":<34} {"rc":>2}  {"trial 2":>8} {"trial 5":>8} {"trial 8":>8} '
          f'{"last":>8}  {"<=0.05@8":>8}  timing', flush=True)
    for rate in (float(r) for r in a.rates.split(',')):
        dt = 1.0 / rate
        for law in a.laws.split(','):
            for label, extra in (
                    ('lockstep', ['--set', f'plant.dt={dt}']),
                    ('ros2_control', ['--external', '--simulate-robot', '--rate', str(rate),
                                      '--dt', str(dt)])):
                name = f'{label} {rate:g} Hz {law}'
                bag = os.path.join(out, f'{label}_{int(rate)}_{law}')
                code, last = run(['--robot', a.robot, '--law', law, '--iterations',
                                  str(a.trials), *extra], bag)
                report(name, code, bag, label != 'lockstep')
        bag = os.path.join(out, f'jtc_{int(rate)}')
        code, last = run(['--robot', a.robot, '--external', 'jtc', '--simulate-robot',
                          '--rate', str(rate), '--dt', str(dt), '--iterations', str(a.trials)],
                         bag)
        report(f'jtc {rate:g} Hz (trial 1: no learning)', code, bag, True, absolute=True)
    return 0


def report(name, code, bag, timing, absolute=False):
    """Print one line of the table."""
    try:
        rms, values = figures(bag)
    except Exception as exc:  # noqa: B902 -- a failed run is a row with its error
        print(f'{name:<34} {code:>2}  unusable bag: {exc}', flush=True)
        return
    finite = np.nonzero(np.isfinite(rms))[0]
    # Relative to trial 1, or to the first trial learned from when trial 1 was not.
    ratio = rms / rms[finite[0]] if finite.size else rms * np.nan

    def at(i):
        return f'{ratio[i]:8.4f}' if i < len(ratio) else f'{"-":>8}'
    ok = 'yes' if len(ratio) >= 8 and ratio[7] <= 0.05 else 'no'
    line = (f'{name:<34} {code:>2}  {at(1)} {at(4)} {at(7)} {ratio[-1]:8.4f}  {ok:>8}')
    if absolute:
        line += f'  trial 1 {rms[0]:.3e} rad, last {rms[-1]:.3e} rad'
    if timing:
        line += (f'  period p50 {pct(values, "period_p50_ns") / 1e6:.2f} ms p99 '
                 f'{pct(values, "period_p99_ns") / 1e6:.2f} ms, delay p50 '
                 f'{pct(values, "delay_p50_ns") / 1e6:.2f} ms p99 '
                 f'{pct(values, "delay_p99_ns") / 1e6:.2f} ms, late ticks '
                 f'{sum(v.get("skipped_ticks", 0) for v in values)}, late samples '
                 f'{sum(v.get("late", 0) for v in values)}, missing '
                 f'{sum(v.get("missing", 0) for v in values)}')
    print(line, flush=True)


if __name__ == '__main__':
    raise SystemExit(main())
