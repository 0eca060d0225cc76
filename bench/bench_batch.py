"""In-process batch simulation: time per 6 s trial (1200 RK4 samples) with the learning law.

    python bench/bench_batch.py [--trials 30]

Prints the median and best time per trial of ``run_trial`` (controller command + plant RK4 step
per sample, learning update at the end; target <= 20 ms), and as a baseline measured in the same
run the bare cost of the 4 x 1200 Pinocchio ABA calls that RK4 needs (the floor any Python
integrator of this model pays), with the ratio between the two.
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
    from ilc_ros.systems.kuc1991.core.law import KucLearningController

    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--trials', type=int, default=30)
    args = parser.parse_args()
    exp = KucExperiment()
    ref = exp.reference()
    plant = make_plant(exp)
    ctrl = KucLearningController(ref, exp.gains)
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
    med, best = np.median(times) * 1e3, np.min(times) * 1e3
    base = np.median(floor) * 1e3
    print(f'batch trial (1200 samples, RK4, dt 5 ms, learning): median {med:.2f} ms, '
          f'best {best:.2f} ms over {args.trials} trials (target <= 20 ms)')
    print(f'baseline: 4800 bare pin.aba calls: median {base:.2f} ms; ratio trial / baseline '
          f'{med / base:.2f}')
    print(f'per sample: {1e3 * med / 1200:.1f} us (controller + RK4 step)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
