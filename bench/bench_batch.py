"""In-process batch simulation: time per 6 s trial (1200 RK4 samples) with the learning law.

    python bench/bench_batch.py [--trials 30]

Prints the median and best time per trial of ``run_trial`` (controller command + plant RK4 step
per sample, learning update at the end), and as a baseline measured in the same
run the bare cost of the 4 x 1200 Pinocchio ABA calls that RK4 needs (the floor any Python
integrator of this model pays), with the ratio between the two.

Then the same trial for --stack configurations at once (:func:`run_trials` on a
:class:`ManipulatorStack`, what ``ilc_sweep`` runs per task): the time per configuration-trial
against the same 4800 ABA calls per configuration (target <= 2x).
"""

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def main():
    """Measure and print."""
    import pinocchio as pin
    from ilc_ros.systems.kuc1991.core.batch import KucExperiment, make_plant, run_trial
    from ilc_ros.core.joint_space.controller import JointLearningController

    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--trials', type=int, default=30)
    parser.add_argument('--stack', type=int, default=16,
                        help='configurations run together in the stacked measurement')
    args = parser.parse_args()
    from ilc_ros.core.models.manipulator import ManipulatorStack
    from ilc_ros.systems.kuc1991.core.batch import run_trials
    exp = KucExperiment()
    ref = exp.reference()
    plant = make_plant(exp)
    ctrl = JointLearningController(ref, exp.gains)
    times = []
    for _ in range(args.trials):
        t0 = time.perf_counter()
        run_trial(plant, ctrl)
        times.append(time.perf_counter() - t0)
    model, data = plant.model, plant.data
    q, v, tau = ref.q[0].copy(), ref.dq[0].copy(), np.ones(3)
    floor = []
    for _ in range(args.trials):
        t0 = time.perf_counter()
        for _ in range(4 * (ref.n_samples - 1)):
            pin.aba(model, data, q, v, tau)
        floor.append(time.perf_counter() - t0)
    stack = ManipulatorStack([make_plant(exp) for _ in range(args.stack)])
    ctrls = [JointLearningController(ref, exp.gains) for _ in range(args.stack)]
    stacked = []
    for _ in range(max(3, args.trials // 4)):
        t0 = time.perf_counter()
        run_trials(stack, ctrls)
        stacked.append((time.perf_counter() - t0) / args.stack)
    med, best = np.median(times) * 1e3, np.min(times) * 1e3
    base = np.median(floor) * 1e3
    print(f'batch trial (1200 samples, RK4, dt 5 ms, learning): median {med:.2f} ms, '
          f'best {best:.2f} ms over {args.trials} trials')
    print(f'baseline: 4800 bare pin.aba calls: median {base:.2f} ms; ratio trial / baseline '
          f'{med / base:.2f}')
    print(f'per sample: {1e3 * med / 1200:.1f} us (controller + RK4 step)')
    smed = np.median(stacked) * 1e3
    print(f'stacked, {args.stack} configurations at once: median {smed:.2f} ms per '
          f'configuration-trial; ratio to its 4800 bare pin.aba calls {smed / base:.2f} '
          f'(target <= 2); {med / smed:.2f}x the one-at-a-time trial')
    return 0


if __name__ == '__main__':
    sys.exit(main())
