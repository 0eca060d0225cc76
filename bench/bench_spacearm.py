"""Space manipulator: the paper's cost claim measured, and the three controllers compared.

    nice -n 10 python bench/bench_spacearm.py cost [--links 2 3 6 12 24] [--rank-max 12]
    nice -n 10 python bench/bench_spacearm.py compare [--trials 20]
    nice -n 10 python bench/bench_spacearm.py formulations [--trials 10]
    nice -n 10 python bench/bench_spacearm.py checks

``checks``: the independent checks with their numbers: momentum drift against dt (RKMK4, and
plain RK4 on body velocities for contrast), the controllers' model against the plant's RNEA at
random states, the reduced model's simulation against the free-flyer plant.

``cost``: times (CPU time, median of 7) one control step (torque ``Y theta_hat + G dy_r`` and
adaptation direction ``Y^T s``) against n for the recursive law and for the explicit regressor,
for the paper's momentum-reduced form and for the O(n) option (base linear velocity and
acceleration measured); counts the identifiable parameter combinations (numerical rank of the
regressor stacked over random states, columns normalized, relative tolerance 1e-9) against n;
fits growth exponents ``t ~ n^p`` on n >= 3 (log-log least squares).

``compare``: per-trial table of the three controllers (adaptive, computed_torque, ilc) on the
default experiment, and the model torque error of the adaptive law. ``formulations``: the
adaptive law's tracking with the paper's reduced form beside the measured-base form.
"""

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _time(fn, repeat=7, number=None):
    """Median CPU time of one call (s): process time, so other load on the machine counts less."""
    clock = time.process_time
    if number is None:
        t0 = clock()
        fn()
        once = clock() - t0
        number = max(1, int(0.05 / max(once, 1e-7)))
    samples = []
    for _ in range(repeat):
        t0 = clock()
        for _ in range(number):
            fn()
        samples.append((clock() - t0) / number)
    return float(np.median(samples))


def _fit(ns, values):
    ns, values = np.asarray(ns, dtype=float), np.asarray(values, dtype=float)
    keep = ns >= 3
    return float(np.polyfit(np.log(ns[keep]), np.log(values[keep]), 1)[0])


def _rank(model, rng, rows_per_col=1.5):
    """Numerical rank of Y (controlled rows) stacked over random states."""
    cols = model.layout.size
    ctrl = model.controlled
    n_states = int(np.ceil(rows_per_col * cols / model.ny)) + 4
    blocks = []
    for _ in range(n_states):
        x, dx, dx_r, ddx_r = (rng.normal(size=model.nx) for _ in range(4))
        blocks.append(model.regressor(x, dx, dx_r, ddx_r)[ctrl])
    Y = np.concatenate(blocks)
    norms = np.linalg.norm(Y, axis=0)
    Y = Y[:, norms > 1e-12 * norms.max()] / norms[norms > 1e-12 * norms.max()]
    sv = np.linalg.svd(Y, compute_uv=False)
    return int(np.sum(sv > 1e-9 * sv[0]))


def cost(args):
    """Time the control step and count parameters against n."""
    from ilc_ros.systems.spacearm.core.model import SpaceArmParams
    from ilc_ros.systems.spacearm.core.reduced import parameters_of, SpaceArmControlModel

    rng = np.random.default_rng(0)
    rows = []
    for n in args.links:
        params = SpaceArmParams.default(n)
        row = {'n': n}
        for form in ('reduced', 'measured_base'):
            model = SpaceArmControlModel(params, form)
            theta = parameters_of(params, model.layout)
            x, dx, dx_r, ddx_r, s = (rng.normal(size=model.nx) for _ in range(5))
            h = rng.normal(size=3)

            def recursive():
                return model.torque_and_gradient(x, dx, dx_r, ddx_r, h, theta, s)

            def explicit():
                Y = model.regressor(x, dx, dx_r, ddx_r)
                return Y @ theta + model.gyroscopic(x, dx_r, h), Y.T @ s

            row[form] = {'params': model.layout.size, 'recursive': _time(recursive),
                         'explicit': _time(explicit, repeat=3)}
            if form == 'reduced':
                nb = model.layout.n_bodies
                dmat, wmat = rng.normal(size=(nb, 3, 4)), rng.normal(size=(nb, 3, 4))
                upair = model.layout.pair(theta)

                def pair_part():
                    np.einsum('kib,jkab->jia', dmat, upair)
                    return np.einsum('jia,kib->jkab', wmat, dmat)

                row[form]['pair'] = _time(pair_part)
            if form == 'measured_base' or n <= args.rank_max:
                t0 = time.perf_counter()
                row[form]['rank'] = _rank(model, rng)
                row[form]['rank_seconds'] = time.perf_counter() - t0
        rows.append(row)
        r, m = row['reduced'], row['measured_base']
        print(f"n={n:3d}  reduced: P={r['params']:6d} rank={r.get('rank', '-')!s:>5} "
              f"recursive {1e6 * r['recursive']:8.0f} us  explicit {1e6 * r['explicit']:9.0f} us"
              f" (pair part {1e6 * r['pair']:6.1f} us) | measured_base: P={m['params']:4d} "
              f"rank={m['rank']:4d} recursive {1e6 * m['recursive']:6.0f} us  explicit "
              f"{1e6 * m['explicit']:7.0f} us",
              flush=True)
    ns = [r['n'] for r in rows]
    print('\nfitted exponents p in t ~ n^p (n >= 3):')
    for form in ('reduced', 'measured_base'):
        for what in ('recursive', 'explicit', 'pair'):
            if what in rows[0][form]:
                values = [r[form][what] for r in rows]
                p = _fit(ns, values)
                last = np.log(values[-1] / values[-2]) / np.log(ns[-1] / ns[-2])
                print(f'  {form:13s} {what:9s} time: p = {p:.2f} (between n = {ns[-2]} and '
                      f'{ns[-1]}: {last:.2f})')
        with_rank = [r for r in rows if 'rank' in r[form]]
        if len(with_rank) >= 2:
            p = _fit([r['n'] for r in with_rank], [r[form]['rank'] for r in with_rank])
            print(f'  {form:13s} identifiable combinations: p = {p:.2f} '
                  f"({', '.join(str(r[form]['rank']) for r in with_rank)} for n = "
                  f"{', '.join(str(r['n']) for r in with_rank)})")
            if len(with_rank) >= 3:
                coef = np.polyfit([r['n'] for r in with_rank],
                                  [r[form]['rank'] for r in with_rank], 2)
                print(f'  {form:13s} quadratic fit of the count: '
                      f'{coef[0]:.3f} n^2 + {coef[1]:.3f} n + {coef[2]:.3f}')
        print(f'  {form:13s} lifted parameters: p = '
              f"{_fit(ns, [r[form]['params'] for r in rows]):.2f}")
    return 0


def _summary(metrics):
    out = {'arm': metrics['rms_arm_error_total'], 'att': metrics['rms_attitude_error'],
           'wheel': float(np.max(metrics['peak_wheel_speed'])),
           'tau_w': float(np.max(metrics['peak_wheel_torque'])),
           'tau_a': float(np.max(metrics['peak_arm_torque'])), 'sat': metrics['saturated_samples']}
    for key in ('model_torque_error', 'theta_error', 'theta_excess', 'V_rise_ratio'):
        if key in metrics:
            out[key] = metrics[key]
    return out


def compare(args):
    """Run the three controllers and print their per-trial figures."""
    from ilc_ros.systems.spacearm.core.batch import run_batch, SpaceArmExperiment

    tables = {}
    for controller in ('computed_torque', 'adaptive', 'ilc'):
        t0 = time.perf_counter()
        exp = SpaceArmExperiment(controller=controller, n_iterations=args.trials,
                                 monitor=args.monitor)
        tables[controller] = [_summary(m) for m in run_batch(exp)]
        print(f'{controller}: {time.perf_counter() - t0:.1f} s', file=sys.stderr, flush=True)
    print('trial | rms arm error (mrad): computed_torque adaptive ilc | rms attitude error '
          '(mrad): ct ad ilc | adaptive: model torque error, theta error, theta excess, '
          'V rise ratio | peak wheel torque (N m) ct ad ilc | saturated samples ct ad ilc')
    for i in range(args.trials):
        ct, ad, il = (tables[c][i] for c in ('computed_torque', 'adaptive', 'ilc'))
        print(f"{i + 1:5d} | {1e3 * ct['arm']:8.3f} {1e3 * ad['arm']:8.3f} {1e3 * il['arm']:8.3f}"
              f" | {1e3 * ct['att']:7.3f} {1e3 * ad['att']:7.3f} {1e3 * il['att']:7.3f} | "
              f"{ad['model_torque_error']:.4f} {ad['theta_error']:.4f} "
              f"{ad['theta_excess']:7.3f} {ad.get('V_rise_ratio', float('nan')):.2e} | "
              f"{ct['tau_w']:5.2f} {ad['tau_w']:5.2f} {il['tau_w']:5.2f} | "
              f"{ct['sat']:4d} {ad['sat']:4d} {il['sat']:4d}")
    return 0


def formulations(args):
    """Run the adaptive law with the paper's reduced model and with the measured-base option."""
    from ilc_ros.systems.spacearm.core.batch import run_batch, SpaceArmExperiment

    out = {}
    for form in ('reduced', 'measured_base'):
        t0 = time.perf_counter()
        exp = SpaceArmExperiment(controller='adaptive', formulation=form,
                                 n_iterations=args.trials, monitor=False)
        out[form] = [_summary(m) for m in run_batch(exp)]
        print(f'{form}: {time.perf_counter() - t0:.1f} s', file=sys.stderr, flush=True)
    print('trial | rms arm error (mrad) reduced measured_base | rms attitude (mrad) | '
          'model torque error')
    for i in range(args.trials):
        r, m = out['reduced'][i], out['measured_base'][i]
        print(f"{i + 1:5d} | {1e3 * r['arm']:8.3f} {1e3 * m['arm']:8.3f} | "
              f"{1e3 * r['att']:7.3f} {1e3 * m['att']:7.3f} | {r['model_torque_error']:.4f} "
              f"{m['model_torque_error']:.4f}")
    return 0


def _drift(plant_cls, params, dt, naive=False, horizon=2.0, block=0.04):
    import types

    plant = plant_cls(params, dt)
    n = params.n_links
    plant.reset(np.linspace(0.2, -0.8, n), np.linspace(0.3, -0.4, n),
                base_v=[0.02, -0.01, 0.03, 0.05, -0.04, 0.06], wheel_dq=[20.0, -30.0, 10.0])
    if naive:
        plant._rkmk4 = types.MethodType(_plain_rk4, plant)
    h0 = plant.momentum()
    rng = np.random.default_rng(7)
    for _ in range(int(round(horizon / block))):
        tau = rng.uniform(-1.0, 1.0, n + 3) * plant.torque_limits
        for _ in range(int(round(block / dt))):
            plant.step(tau)
    d = plant.momentum() - h0
    return np.linalg.norm(d[:3]), np.linalg.norm(d[3:]), np.linalg.norm(h0[3:])


def _euler_rate_dot(euler, rates):
    """dE/dt of the Z-Y-X Euler rate matrix, written out."""
    _, th, ph = euler
    _, dth, dph = rates
    d_th = np.array([[-np.cos(th), 0, 0], [-np.sin(ph) * np.sin(th), 0, 0],
                     [-np.cos(ph) * np.sin(th), 0, 0]])
    d_ph = np.array([[0, 0, 0], [np.cos(ph) * np.cos(th), -np.sin(ph), 0],
                     [-np.sin(ph) * np.cos(th), -np.cos(ph), 0]])
    return dth * d_th + dph * d_ph


def _plain_rk4(self, q, v, tau, h):
    """RK4 with pin.integrate but body velocities as stage slopes (no dexp^-1): for contrast."""
    import pinocchio as pin

    m, d = self.model, self.data
    a1 = pin.aba(m, d, q, v, tau).copy()
    v2 = v + 0.5 * h * a1
    a2 = pin.aba(m, d, pin.integrate(m, q, 0.5 * h * v), v2, tau).copy()
    v3 = v + 0.5 * h * a2
    a3 = pin.aba(m, d, pin.integrate(m, q, 0.5 * h * v2), v3, tau).copy()
    v4 = v + h * a3
    a4 = pin.aba(m, d, pin.integrate(m, q, h * v3), v4, tau).copy()
    return (pin.integrate(m, q, h / 6.0 * (v + 2.0 * (v2 + v3) + v4)),
            v + h / 6.0 * (a1 + 2.0 * (a2 + a3) + a4))


def checks(args):
    """Print the numbers behind the independent checks of the test suite."""
    import pinocchio as pin
    from scipy.integrate import solve_ivp

    from ilc_ros.systems.spacearm.core.model import (
        build_plant_model, euler_from_rotation, euler_rate_matrix, quaternion_xyzw,
        rotation_from_euler, SpaceArmParams)
    from ilc_ros.systems.spacearm.core.plant import SpaceArmPlant
    from ilc_ros.systems.spacearm.core.reduced import parameters_of, SpaceArmControlModel

    params = SpaceArmParams.default(3)
    print('momentum drift after 2 s of random torques (up to the limits), |L_0| =',
          f'{_drift(SpaceArmPlant, params, 0.01)[2]:.3g} N m s:')
    for naive in (False, True):
        rows = [(dt,) + _drift(SpaceArmPlant, params, dt, naive)[:2]
                for dt in (0.02, 0.01, 0.005, 0.0025)]
        name = 'plain RK4 (contrast)' if naive else 'RKMK4 (the plant)'
        for i, (dt, lin, ang) in enumerate(rows):
            ratio = '' if i == 0 else (f'  ratios {rows[i - 1][1] / lin:6.2f} '
                                       f'{rows[i - 1][2] / ang:6.2f}')
            print(f'  {name:21s} dt {dt:7.4f} s: linear {lin:.3e} N s, angular {ang:.3e} '
                  f'N m s{ratio}')
    rng = np.random.default_rng(0)
    for n in (3, 7, 12):
        p = SpaceArmParams.default(n)
        cm = SpaceArmControlModel(p)
        theta = parameters_of(p, cm.layout)
        model = build_plant_model(p)
        data = model.createData()
        A, Ja = p.wheel_axes, p.wheel_spin_inertias
        worst, scale = 0.0, 0.0
        for _ in range(50):
            y = rng.uniform(-1.2, 1.2, cm.ny)
            dy, ddy = rng.normal(size=cm.ny), rng.normal(size=cm.ny)
            wr, wa = 50.0 * rng.normal(size=3), 5.0 * rng.normal(size=3)
            E = euler_rate_matrix(y[:3])
            omega, domega = E @ dy[:3], E @ ddy[:3] + _euler_rate_dot(y[:3], dy[:3]) @ dy[:3]
            q = np.concatenate((np.zeros(3), quaternion_xyzw(rotation_from_euler(y[:3])), y[3:],
                                np.zeros(3)))
            v = np.concatenate((np.zeros(3), omega, dy[3:], wr))
            cmap = pin.computeCentroidalMap(model, data, q)
            v[:3] = np.linalg.solve(cmap[:3, :3], -cmap[:3, 3:] @ v[3:])
            a = np.concatenate((np.zeros(3), domega, ddy[3:], wa))
            a[:3] = -pin.rnea(model, data, q, v, a)[:3] / p.total_mass()
            tau = pin.rnea(model, data, q, v, a)
            h = A @ (Ja * (A.T @ omega + wr))
            pdot = Ja * (A.T @ domega + wa)
            mt = cm.inverse_dynamics(y, dy, ddy, h, theta)
            err = np.concatenate((mt[:3] + E.T @ A @ pdot - E.T @ tau[3:6], mt[3:] - tau[6:6 + n]))
            worst, scale = max(worst, np.abs(err).max()), max(scale, np.abs(tau).max())
        print(f'model vs plant RNEA, n = {n:2d}, 50 random states: max |error| {worst:.2e} N m '
              f'(torques up to {scale:.0f} N m)')
    cm = SpaceArmControlModel(params)
    theta = parameters_of(params, cm.layout)
    A, Ja = params.wheel_axes, params.wheel_spin_inertias
    torques = rng.uniform(-0.6, 0.6, (40, 6)) * params.torque_limits
    plant = SpaceArmPlant(params, 0.005, substeps=2)
    y0 = np.array([0.0, 0.0, 0.0, 0.2, 0.5, -1.0])
    plant.reset(y0[3:], wheel_dq=[15.0, -10.0, 25.0])
    zero = np.zeros(cm.ny)

    def rhs(_, state, tau):
        y, dy, pw = state[:6], state[6:12], state[12:]
        gen = np.concatenate((cm.attitude_force(y, tau[3:]), tau[:3]))
        bias = cm.torque(y, dy, dy, zero, A @ pw, theta)
        ddy = np.linalg.solve(cm.mass_matrix(y, theta), gen - bias)
        return np.concatenate((dy, ddy, tau[3:]))

    state = np.concatenate((y0, np.zeros(6), Ja * np.array([15.0, -10.0, 25.0])))
    for tau in torques:
        state = solve_ivp(rhs, (0.0, 0.05), state, method='DOP853', rtol=1e-11, atol=1e-12,
                          args=(tau,)).y[:, -1]
        for _ in range(10):
            plant.step(tau)
    euler = euler_from_rotation(plant.base_rotation)
    wheel = state[12:] / Ja - A.T @ plant.v[3:6]
    print('reduced model (DOP853, rtol 1e-11) vs free-flyer plant (RKMK4, h = 2.5 ms), 2 s of '
          'random held torques:')
    print(f'  attitude {np.abs(state[:3] - euler).max():.2e} rad (base turned '
          f'{np.abs(euler).max():.3f} rad), arm {np.abs(state[3:6] - plant.q[7:10]).max():.2e}'
          f' rad, arm rates {np.abs(state[9:12] - plant.v[6:9]).max():.2e} rad/s, wheel rates '
          f'{np.abs(wheel - plant.v[9:12]).max():.2e} rad/s')
    return 0


def main():
    """Parse the command line and run the chosen measurement."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    sub = parser.add_subparsers(dest='what', required=True)
    p_cost = sub.add_parser('cost')
    p_cost.add_argument('--links', type=int, nargs='+', default=[2, 3, 6, 12, 24])
    p_cost.add_argument('--rank-max', type=int, default=12,
                        help='largest n whose reduced-form rank is computed (SVD cost)')
    p_cmp = sub.add_parser('compare')
    p_cmp.add_argument('--trials', type=int, default=20)
    p_cmp.add_argument('--monitor', action='store_true', help='also evaluate V per sample')
    p_form = sub.add_parser('formulations')
    p_form.add_argument('--trials', type=int, default=10)
    sub.add_parser('checks')
    args = parser.parse_args()
    return {'cost': cost, 'compare': compare, 'formulations': formulations,
            'checks': checks}[args.what](args)


if __name__ == '__main__':
    sys.exit(main())
