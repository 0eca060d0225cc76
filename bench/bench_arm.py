"""The arm system's batch trial against its bare ABA calls, alone and stacked (issue 15).

    python bench/bench_arm.py [--robot panda] [--stack 16] [--rounds 5]

One trial of the arm's batch run (the joint-space controller's command and the plant's RK4 step
per sample: ``ilc_ros.core.joint_space.run_trial`` on a Pinocchio plant) on the robot's default
trajectory, and ``--stack`` configurations of it at once (``run_trials`` on a PinocchioStack).
As the baseline, measured in the same run: the ``4 * substeps * n_samples`` bare ``pin.aba``
calls RK4 needs on the same model and states. Prints min/median/max over the rounds and the
ratios (target: at most 3x alone, 2x per configuration stacked). The robot: the 7-DOF Panda when
the example-robot-data extra is installed, else the 6-DOF PUMA 560.
"""

import argparse
import os
import statistics
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


def main(argv=None):
    """Run the bench; print the figures."""
    import pinocchio as pin

    from ilc_ros.core.engines.pinocchio import PinocchioStack
    from ilc_ros.core.joint_space import JointLearningController, run_trial, run_trials
    from ilc_ros.core.models.robot import robot_available
    from ilc_ros.systems.arm import SYSTEM
    from ilc_ros.systems.arm.core.batch import ArmExperiment

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--robot', default=None)
    p.add_argument('--stack', type=int, default=16)
    p.add_argument('--rounds', type=int, default=5)
    args = p.parse_args(argv)
    robot = args.robot or ('panda' if robot_available('panda')[0] else 'puma560_6dof')
    exp = ArmExperiment.from_settings(SYSTEM.settings({'plant': {'robot': robot},
                                                       'controller': {'robot': robot}}), 1)
    ref, model = exp.reference, exp.arm.model
    n_calls = 4 * exp.substeps * (ref.n_samples - 1)
    data = model.createData()
    qs = np.repeat(ref.q[:-1], 4 * exp.substeps, axis=0)
    vs = np.repeat(ref.dq[:-1], 4 * exp.substeps, axis=0)
    taus = np.zeros_like(qs)

    def bare():
        aba = pin.aba
        for q, v, t in zip(qs, vs, taus):
            aba(model, data, q, v, t)

    plant = exp.make_plant()
    ctrl = JointLearningController(ref, exp.gains)

    def alone():
        run_trial(plant, ctrl, learn=True)

    stack = PinocchioStack([exp.make_plant() for _ in range(args.stack)])
    ctrls = [JointLearningController(ref, exp.gains) for _ in range(args.stack)]

    def stacked():
        run_trials(stack, ctrls, learn=True)

    times = {'bare': [], 'alone': [], 'stacked': []}
    for _ in range(args.rounds):
        for name, job in (('bare', bare), ('alone', alone), ('stacked', stacked)):
            t = time.perf_counter()
            job()
            times[name].append(time.perf_counter() - t)
    print(f'robot {robot} ({len(exp.arm.joint_names)} joints), {ref.n_samples} samples at '
          f'{ref.dt * 1e3:g} ms, substeps {exp.substeps}; {n_calls} ABA calls per trial; '
          f'{args.rounds} rounds')
    med = {k: statistics.median(v) for k, v in times.items()}
    for name, label in (('bare', 'bare ABA calls'), ('alone', 'one trial alone'),
                        ('stacked', f'{args.stack} stacked')):
        v = times[name]
        per = args.stack if name == 'stacked' else 1
        each = f' ({med[name] / per * 1e3:.2f} ms per configuration)' if per > 1 else ''
        print(f'{label:>18}: min {min(v) * 1e3:8.2f} ms, median {med[name] * 1e3:8.2f} ms, '
              f'max {max(v) * 1e3:8.2f} ms{each}')
    print(f'ratio alone / bare ABA: {med["alone"] / med["bare"]:.2f} (target <= 3)')
    print(f'ratio stacked per configuration / bare ABA: '
          f'{med["stacked"] / args.stack / med["bare"]:.2f} (target <= 2)')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
