"""How the learning update and the batch trial cost grow with joints and samples (issue 17).

    python bench/bench_scaling.py [--samples 1200 6000 12000] [--robots puma560 ...]
                                  [--rounds 3] [--dt 0.005]

For each robot (3, 6 and 7 joints: the PUMA 560 of Kuc, Nam and Lee, its 6-DOF version, and the
Panda when the ``[robots]`` extra is installed) and each number of samples N (the robot's
``default`` excitation stretched to ``N * dt``), measured in one run:

* **update**: the learning update between two trials for each law: ``kuc`` (the paper's
  ``H + beta * shift(K e + L de)``), ``pd_q`` (PD learning through the zero-phase Q-filter) and
  ``norm_optimal`` (one backward and one forward Riccati sweep), median over --rounds;
* **set-up**: what the law computes once per reference (norm-optimal: the closed loop
  linearised along the reference and the Riccati recursion; pd_q: the filter);
* **trial**: one batch trial (controller command and the plant's RK4 step per sample,
  Pinocchio engine), median over --rounds.

It prints a table per robot and, per law, the exponent p of a least-squares fit
``time = c N^p`` over the sample counts (p = 1: linear) and the fitted cost per sample (the slope
of ``time = a + b N``, in microseconds per sample).
"""

import argparse
import os
import statistics
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

LAWS = ('kuc', 'pd_q', 'norm_optimal')


def _median_time(func, rounds):
    times = []
    for _ in range(rounds):
        t = time.perf_counter()
        func()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def _experiment(robot, n_samples, dt):
    """Return ``(arm, reference, gains, substeps)`` for ``robot`` over ``n_samples`` samples."""
    from ilc_ros.core import trajectories as tr
    from ilc_ros.systems.arm import SYSTEM
    from ilc_ros.systems.arm.core.setup import gains_for, robot_from, substeps_for
    settings = SYSTEM.settings({'plant': {'robot': robot, 'dt': dt},
                                'controller': {'robot': robot}})
    plant, ctrl = settings['arm_plant'], settings['arm_controller']
    arm = robot_from(plant)
    names = list(arm.joint_names)
    duration = (n_samples - 1) * dt
    waypoints = tr.named_trajectory('default', names, lower=arm.lower, upper=arm.upper,
                                    velocity_limits=arm.velocity_limits, duration=duration,
                                    home=arm.home)
    reference = tr.sample(waypoints, dt, names)
    gains, _ = gains_for(ctrl, arm, reference)
    return arm, reference, gains, substeps_for(plant, arm)


def measure(robot, n_samples, dt, rounds):
    """Return ``{figure: seconds}`` for one robot and trial length."""
    from ilc_ros.core.engines import make_plant
    from ilc_ros.core.joint_space import JointLearningController, LawSettings, run_trial
    arm, ref, gains, substeps = _experiment(robot, n_samples, dt)
    plant = make_plant(arm, 'pinocchio', ref.dt, substeps)
    out = {'joints': len(arm.joint_names), 'samples': ref.n_samples, 'substeps': substeps}
    ctrl = JointLearningController(ref, gains)
    out['trial'] = _median_time(lambda: run_trial(plant, ctrl, learn=False), rounds)
    record = run_trial(plant, ctrl, learn=False)
    for name in LAWS:
        t = time.perf_counter()
        law = LawSettings(law=name).build(ref, gains, arm.model)
        out[f'setup {name}'] = time.perf_counter() - t
        learner = JointLearningController(ref, gains, law=law)

        def update():
            learner.learn(record)
        out[f'update {name}'] = _median_time(update, rounds)
    return out


def _fit(ns, ts):
    """Return ``(exponent p of t = c N^p, slope b of t = a + b N in s/sample)``."""
    ns, ts = np.asarray(ns, float), np.asarray(ts, float)
    p = np.polyfit(np.log(ns), np.log(ts), 1)[0]
    b = np.polyfit(ns, ts, 1)[0]
    return float(p), float(b)


def main(argv=None):
    """Run the bench; print the tables and fits."""
    from ilc_ros.core.models.robot import robot_available

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--samples', type=int, nargs='+', default=[1200, 6000, 12000])
    p.add_argument('--robots', nargs='+', default=None,
                   help='bundled robots (default: puma560, puma560_6dof and panda if installed)')
    p.add_argument('--rounds', type=int, default=3)
    p.add_argument('--dt', type=float, default=0.005)
    args = p.parse_args(argv)
    robots = args.robots or ['puma560', 'puma560_6dof'] + (
        ['panda'] if robot_available('panda')[0] else [])
    if args.robots is None and 'panda' not in robots:
        print('(panda, 7 joints, needs the [robots] extra: not installed, skipped)')
    figures = ['trial'] + [f'update {law}' for law in LAWS] + [f'setup {law}' for law in LAWS]
    print(f'dt {args.dt * 1e3:g} ms; medians of {args.rounds} rounds; times in ms; '
          f'load average {os.getloadavg()[0]:.2f}')
    measure(robots[0], 200, args.dt, 1)        # warm-up: imports and first-call costs
    fits = {}
    for robot in robots:
        rows = []
        for n in args.samples:
            rows.append(measure(robot, n, args.dt, args.rounds))
            r = rows[-1]
            print(f'  {robot} N={r["samples"]}: ' + ', '.join(
                f'{f} {1e3 * r[f]:.2f}' for f in figures), flush=True)
        head = f'{"robot":>14} {"joints":>6} {"samples":>7} ' + ' '.join(
            f'{f:>20}' for f in figures)
        print(head)
        for r in rows:
            print(f'{robot:>14} {r["joints"]:>6} {r["samples"]:>7} ' + ' '.join(
                f'{1e3 * r[f]:>20.2f}' for f in figures))
        for f in figures:
            fits[(robot, f)] = _fit([r['samples'] for r in rows], [r[f] for r in rows])
    if len(args.samples) > 1:
        print('\nfit over the sample counts: exponent p of time = c N^p (1 = linear); '
              'slope b of time = a + b N')
        for robot in robots:
            for f in figures:
                pw, b = fits[(robot, f)]
                print(f'{robot:>14} {f:>20}: p = {pw:5.2f}, b = {1e6 * b:9.3f} us/sample')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
