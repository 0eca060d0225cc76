"""The two engines of ilc_ros.core.engines: time per 6 s trial (1200 samples at 5 ms).

    python bench/bench_engines.py [--robot panda] [--substeps 1] [--trials 20]

For each engine (Pinocchio: ManipulatorPlant's RK4 with damping/friction inside; MuJoCo: RK4
mj_step with the torque in qfrc_applied), and for scale the old ManipulatorPlant on the same
model (bare ABA, no damping), one trial steps the plant 1200 times with a recorded torque
sequence (a PD + gravity feed-forward loop along a cosine, recorded once, so the plant alone is
timed). As a baseline measured in the same run: the bare cost of the ``4 * substeps * 1200``
Pinocchio ABA calls RK4 needs on the same model. The jobs are interleaved (each round times
each once) so a busy machine slows them alike. Prints the median and best per trial, the cost
per sample and the ratio of each to the baseline.

The robot: the 7-DOF Panda when the example-robot-data extra is installed, else the PUMA 560
(joints 1-3). The arm is built by ``ilc_ros.core.models.robot.load_arm`` when that module
exists, else by the stand-in of ``test/core/test_engines.py``.
"""

import argparse
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


def load(robot):
    """Load the ArmModel of ``robot`` ('panda', 'puma560', ...), or None if not available."""
    try:
        from ilc_ros.core.models.robot import load_arm, robot_available
    except ImportError:
        sys.path.insert(0, os.path.join(ROOT, 'test'))
        sys.path.insert(0, os.path.join(ROOT, 'test', 'core'))
        import pytest
        import test_engines
        try:
            return test_engines.make_arm(robot, friction_off=False)
        except pytest.skip.Exception:
            return None
    ok, _ = robot_available(robot)
    return load_arm(robot=robot) if ok else None


def torques(arm, samples, dt):
    """Record a PD + gravity feed-forward command sequence on a cosine (N m, (samples, n))."""
    import pinocchio as pin
    from ilc_ros.core.engines import make_plant
    lo = np.where(np.isfinite(arm.lower), arm.lower, -np.pi)
    hi = np.where(np.isfinite(arm.upper), arm.upper, np.pi)
    q0 = 0.5 * (lo + hi)
    model = arm.model
    data = model.createData()
    mass = 1.0 / pin.computeMinverse(model, data, q0).diagonal()
    w, zeta = 20.0, 0.8
    plant = make_plant(arm, 'pinocchio', dt, 4)
    plant.reset(q0, np.zeros_like(q0))
    zero = np.zeros_like(q0)
    out = np.empty((samples, q0.size))
    for k in range(samples):
        phase = 2.0 * np.pi * k * dt / 2.0
        r = q0 + 0.2 * (1.0 - np.cos(phase))
        dr = 0.2 * np.pi * np.sin(phase) * np.ones_like(q0)
        out[k] = (pin.rnea(model, data, r, zero, zero)
                  + mass * (w * w * (r - plant.q) + 2.0 * zeta * w * (dr - plant.dq)))
        plant.step(out[k])
    return q0, out


def main():
    """Measure and print."""
    import pinocchio as pin
    from ilc_ros.core.engines import ENGINES, make_plant
    from ilc_ros.core.models.manipulator import ManipulatorPlant

    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--robot', default=None, help='default: panda, else puma560')
    parser.add_argument('--substeps', type=int, default=1)
    parser.add_argument('--trials', type=int, default=20)
    parser.add_argument('--samples', type=int, default=1200)
    args = parser.parse_args()
    dt = 0.005
    arm = None
    for name in ([args.robot] if args.robot else ['panda', 'puma560']):
        arm = load(name)
        if arm is not None:
            break
    if arm is None:
        print(f'robot {args.robot!r} is not available', file=sys.stderr)
        return 2
    n = len(arm.joint_names)
    q0, cmds = torques(arm, args.samples, dt)
    print(f'{arm.name}: {n} joints, {args.samples} samples at {dt * 1e3:g} ms, '
          f'{args.substeps} RK4 substep(s); damping {np.asarray(arm.damping).max():g}, '
          f'friction {np.asarray(arm.friction).max():g} (max)')
    plants = {engine: make_plant(arm, engine, dt, args.substeps) for engine in ENGINES}
    # The same arm in the old ManipulatorPlant (bare ABA: no damping, no friction), for scale.
    plants['ManipulatorPlant'] = ManipulatorPlant(plants['pinocchio'].model,
                                                  plants['pinocchio'].torque_limits, dt,
                                                  args.substeps)
    model = pin.Model(arm.model)
    data = model.createData()
    q, v, tau = q0.copy(), np.zeros(n), cmds[0].copy()
    calls = 4 * args.substeps * args.samples

    def baseline():
        for _ in range(calls):
            pin.aba(model, data, q, v, tau)

    def trial(plant):
        plant.reset(q0, np.zeros(n))
        step = plant.step
        for cmd in cmds:
            step(cmd)

    jobs = {'aba': baseline}
    jobs.update({name: (lambda p=p: trial(p)) for name, p in plants.items()})
    times = {name: [] for name in jobs}
    for _ in range(args.trials):        # interleaved: each round times every job once
        for name, job in jobs.items():
            t0 = time.perf_counter()
            job()
            times[name].append(time.perf_counter() - t0)
    base = np.median(times['aba'])
    print(f'baseline: {calls} bare pin.aba calls: median {base * 1e3:.2f} ms per trial '
          f'({base / args.samples * 1e6:.1f} us per sample)')
    for name in plants:
        med, best = np.median(times[name]), np.min(times[name])
        ratio = np.median(np.array(times[name]) / np.array(times['aba']))
        print(f'{name:16s}: median {med * 1e3:.2f} ms, best {best * 1e3:.2f} ms per trial '
              f'({med / args.samples * 1e6:.1f} us per sample); ratio to the baseline '
              f'{ratio:.2f} (median of per-round ratios)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
