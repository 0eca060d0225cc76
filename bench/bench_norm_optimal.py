"""Norm-optimal ILC update for the 1200-sample, 3-joint PUMA 560 trial: Riccati vs dense.

    python bench/bench_norm_optimal.py [--repeat 20] [--no-dense]

Measured in the same run:
* the law's set-up: the closed loop linearised along the reference (4 x 1200 analytical ABA
  derivatives, RK4 chained) and the backward Riccati recursion (once per model and weights);
* the update between two trials: one backward and one forward sweep (median of --repeat);
* the dense baseline on the same lifted system: building G (7200 x 3600), forming and
  Cholesky-factorising G^T Q G + R (3600 x 3600, once), and the per-update solve with that
  factor cached (G^T Q e and two triangular solves), with the ratios; and the difference of
  the two answers.
"""

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _timed(func, repeat=1):
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = func()
        times.append(time.perf_counter() - t0)
    return out, float(np.median(times))


def main():
    """Measure and print."""
    from ilc_ros.core.ilc.norm_optimal import dense_factor, dense_solve, NormOptimalSolver
    from ilc_ros.systems.kuc1991.core.batch import KucExperiment
    from ilc_ros.core.joint_space.laws import LawSettings

    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--repeat', type=int, default=20)
    parser.add_argument('--no-dense', action='store_true', help='skip the dense baseline')
    args = parser.parse_args()
    exp = KucExperiment()
    ref = exp.reference()
    law = LawSettings(law='norm_optimal')
    Q = np.array(law.noilc_q_e + law.noilc_q_de)
    R = np.array(law.noilc_r)
    model, t_lin = _timed(lambda: law.linear_model(ref, exp.gains))
    solver, t_ric = _timed(lambda: NormOptimalSolver(model, Q, R))
    e = np.random.default_rng(0).normal(scale=1e-2, size=(ref.n_samples, 6))
    (du, _), t_upd = _timed(lambda: solver.solve(e), args.repeat)
    N, n = model.n_steps, model.n_inputs
    print(f'trial: {N} samples x {n} joints ({N * n} unknowns per update)')
    print(f'set-up (once): linearisation {1e3 * t_lin:.0f} ms, Riccati recursion '
          f'{1e3 * t_ric:.0f} ms')
    print(f'update (Riccati sweeps): median {1e3 * t_upd:.1f} ms over {args.repeat}')
    if args.no_dense:
        return 0
    G, t_G = _timed(model.dense)
    factor, t_fac = _timed(lambda: dense_factor(G, Q, R))
    du_dense, t_dense = _timed(lambda: dense_solve(G, Q, R, e, factor=factor), args.repeat)
    err = np.abs(du_dense - du).max() / np.abs(du_dense).max()
    mb = (G.nbytes + factor[0].nbytes) / 1e6
    print(f'dense baseline: build G {G.shape[0]}x{G.shape[1]} {t_G:.2f} s, form and factor '
          f'G^T Q G + R {t_fac:.2f} s (once; {mb:.0f} MB), update with the cached factor '
          f'median {1e3 * t_dense:.1f} ms')
    print(f'ratios: set-up beyond the shared linearisation, dense (G and its factor) / '
          f'Riccati recursion {(t_G + t_fac) / t_ric:.0f}; update, dense with the cached '
          f'factor / Riccati sweeps {t_dense / t_upd:.2f}')
    first_dense, first_riccati = t_G + t_fac + t_dense, t_ric + t_upd
    print(f'first update from scratch: Riccati {1e3 * first_riccati:.0f} ms, dense '
          f'{1e3 * first_dense:.0f} ms (ratio {first_dense / first_riccati:.1f}); largest '
          f'relative difference of the answers {err:.1e}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
