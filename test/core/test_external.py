"""The ROS-free core of running on an external robot: resampling, homing, hold, reference ILC, JTC.

Every piece is driven here by fakes and clocks the test controls: joint-state streams written
out by hand or generated with injected faults, the PUMA 560 (joints 1-3) simulated by
``ManipulatorPlant`` at 1 kHz with gravity, and an arm stand-in built around its model.
"""

import re
from types import SimpleNamespace

import numpy as np
import pytest

from ilc_ros.core.arrayfile import read_arrays_checked, write_arrays_atomic
from ilc_ros.core.errors import IlcConfigError, IlcValueError, MemoryFileError
from ilc_ros.core.external import (GridSampler, HoldPosition, Homing, interpolate_between_points,
                                   JointOrder, JtcEmulator, make_hold, move_duration, quintic,
                                   ReferenceIlc, sized_pd, StaleInput, subsample, ZeroEffort)
from ilc_ros.core.external.jtc import FLOAT_EPSILON
from ilc_ros.core.external.reference_ilc import MEMORY_VERSION
from ilc_ros.core.ilc.q_filter import shift_rows, ZeroPhaseLowpass
from ilc_ros.core.models.manipulator import ManipulatorPlant
from ilc_ros.core.models.puma560 import build_model, PUMA560_KUC
from ilc_ros.core.trajectory import Reference

MS = 1_000_000                  # ns
DT = 1e-3                       # plant period, s
NAMES = ('joint1', 'joint2', 'joint3')
LOWER = np.array([-2.8, -2.0, -2.5])
UPPER = np.array([2.8, 2.0, 2.5])


def puma_arm(effort_limits=PUMA560_KUC.torque_limits, payload=0.0):
    """Build an ArmModel stand-in around the kuc1991 PUMA model (3 joints, gravity on)."""
    return SimpleNamespace(model=build_model(payload), lower=LOWER.copy(), upper=UPPER.copy(),
                           velocity_limits=np.array([3.0, 3.0, 3.0]),
                           effort_limits=np.array(effort_limits, dtype=float), joint_names=NAMES)


def plant_for(arm, q0):
    plant = ManipulatorPlant(arm.model, arm.effort_limits, DT)
    plant.reset(q0, np.zeros(3))
    return plant


# =============================================================================== resample
def sine_stream(f, rate_hz, duration, offset_ns, amp=1.0):
    """Stamps (ns) and exact samples of q = amp sin(2 pi f t)."""
    period = int(round(1e9 / rate_hz))
    stamps = offset_ns + period * np.arange(int(duration * rate_hz) + 2, dtype=np.int64)
    t = stamps * 1e-9
    w = 2.0 * np.pi * f
    return stamps, amp * np.sin(w * t), amp * w * np.cos(w * t)


def feed(sampler, stamps, q, dq):
    out = []
    for s, qi, dqi in zip(stamps, q, dq):
        out += sampler.add(int(s), [qi], [dqi])
    return out


def test_interpolation_error_table(capsys):
    """The table of resample.py's docstring: Hermite q and linear dq within their error bounds."""
    rows = []
    for f in (1.0, 5.0):
        for rate in (250, 1000):
            for grid_ms in (5, 4, 1):
                stamps, q, dq = sine_stream(f, rate, 2.0, 370_000)
                start = 10 * MS
                n = int((2.0 - 0.02) / (grid_ms * 1e-3))
                errors = {}
                for velocity in ('linear', 'hermite'):
                    sampler = GridSampler(start, grid_ms * MS, n, 1, velocity=velocity)
                    feed(sampler, stamps, q, dq)
                    sampler.finish()
                    assert sampler.valid_for_learning
                    t = (start + grid_ms * MS * np.arange(n)) * 1e-9
                    w = 2.0 * np.pi * f
                    errors['q'] = np.max(np.abs(sampler.q[:, 0] - np.sin(w * t)))
                    errors['dq_' + velocity] = np.max(np.abs(sampler.dq[:, 0] - w * np.cos(w * t)))
                q_linear = np.interp(t, stamps * 1e-9, q)      # the alternative: linear in q
                errors['q_linear'] = np.max(np.abs(q_linear - np.sin(w * t)))
                h = 1.0 / rate
                # classical bounds: cubic Hermite |e| <= h^4/384 max|q''''|, linear h^2/8 max|f''|
                assert errors['q'] <= h ** 4 / 384.0 * w ** 4 * (1 + 1e-6) + 1e-15
                assert errors['dq_linear'] <= h ** 2 / 8.0 * w ** 3 * (1 + 1e-6)
                assert errors['q_linear'] <= h ** 2 / 8.0 * w ** 2 * (1 + 1e-6)
                assert errors['q'] < errors['q_linear'] / 1000.0
                rows.append((f, rate, grid_ms, errors['q_linear'], errors['q'],
                             errors['dq_linear'], errors['dq_hermite']))
    with capsys.disabled():
        print('\nf Hz  robot Hz  grid ms   q linear   q Hermite   dq linear  dq Hermite')
        for row in rows:
            print('%4g  %8d  %7d  %9.2e  %10.2e  %10.2e  %10.2e' % row)


def test_noise_is_not_amplified_by_hermite_positions():
    rng = np.random.default_rng(3)
    stamps, q, dq = sine_stream(1.0, 1000, 2.0, 370_000)
    qn = q + 1e-5 * rng.standard_normal(q.size)
    dqn = dq + 1e-3 * rng.standard_normal(dq.size)
    results = {}
    for velocity in ('linear', 'hermite'):
        sampler = GridSampler(10 * MS, MS, 1900, 1, velocity=velocity)
        feed(sampler, stamps, qn, dqn)
        t = (10 * MS + MS * np.arange(1900)) * 1e-9
        results[velocity] = (np.sqrt(np.mean((sampler.q[:, 0] - np.sin(2 * np.pi * t)) ** 2)),
                             np.sqrt(np.mean((sampler.dq[:, 0] - 2 * np.pi * np.cos(
                                 2 * np.pi * t)) ** 2)))
    assert results['linear'][0] < 1.2e-5          # no more than the position noise itself
    assert results['linear'][1] < 1.5e-3          # linear dq: about the velocity noise
    assert results['hermite'][1] > 5 * results['linear'][1]   # the derivative amplifies it


def test_aligned_stamps_are_taken_as_they_are():
    sampler = GridSampler(100 * MS, MS, 5, 2)
    got = []
    for k in range(6):
        got += sampler.add(100 * MS + k * MS, [k, -k], [10 * k, 1.0])
    assert [p.k for p in got] == [0, 1, 2, 3, 4]
    assert not any(p.missing for p in got)
    np.testing.assert_array_equal(sampler.q, [[k, -k] for k in range(5)])
    np.testing.assert_array_equal(sampler.dq, [[10 * k, 1.0] for k in range(5)])
    assert list(sampler.gap_ns) == [0] * 5
    assert sampler.valid_for_learning
    assert sampler.add(200 * MS, [0, 0], [0, 0]) == []     # after the last point: nothing new


def test_hermite_by_hand():
    # q from 0 (slope 1) to 1 (slope 0) over 1 s, sampled half-way: 0.625 (cubic Hermite)
    sampler = GridSampler(500 * MS, MS, 1, 1, max_gap_ns=2_000 * MS)
    assert sampler.add(0, [0.0], [1.0]) == []
    (point,) = sampler.add(1_000 * MS, [1.0], [0.0])
    assert point.k == 0 and not point.missing
    assert point.q[0] == pytest.approx(0.625, abs=1e-15)
    assert point.dq[0] == pytest.approx(0.5, abs=1e-15)       # linear in dq


def test_first_message_after_the_start_leaves_the_early_points_missing():
    sampler = GridSampler(0, MS, 10, 1)
    got = sampler.add(int(3.5 * MS), [0.0], [0.0])
    assert [(p.k, p.missing, p.q) for p in got] == [
        (0, True, None), (1, True, None), (2, True, None), (3, True, None)]
    assert np.all(np.isnan(sampler.q[:4]))
    got = sampler.add(int(4.5 * MS), [1.0], [0.0])
    assert [(p.k, p.missing) for p in got] == [(4, False)]
    assert not sampler.valid_for_learning


def test_a_gap_wider_than_max_gap_is_missing_never_filled():
    sampler = GridSampler(0, MS, 40, 1, max_gap_ns=5 * MS)
    for s in range(0, 11):                          # 0..10 ms, every ms
        sampler.add(s * MS, [s], [1.0])
    got = sampler.add(20 * MS, [20.0], [1.0])       # 10 ms silence
    assert [p.k for p in got] == list(range(11, 21))
    assert [p.missing for p in got] == [True] * 9 + [False]     # 20 ms is exact
    assert np.all(np.isnan(sampler.q[11:20])) and np.all(np.isnan(sampler.dq[11:20]))
    assert list(sampler.gap_ns[11:20]) == [10 * MS] * 9
    for s in range(22, 40, 2):                      # 2 ms gaps: within max_gap
        sampler.add(s * MS, [s], [1.0])
    counts = sampler.finish()
    assert counts['missing'] == 9 + 1               # the gap, and 39 ms: no message after it
    assert counts['resolved'] == 40 and not sampler.valid_for_learning
    np.testing.assert_allclose(sampler.q[21:39, 0], np.arange(21, 39), atol=1e-12)


def test_duplicates_out_of_order_late_and_timing_are_counted():
    sampler = GridSampler(0, MS, 20, 1, latency_ns=2 * MS)
    arrival = {}
    order = [0, 1, 2, 2, 3, 5, 4, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20]
    late_stamps = {9: 5 * MS}           # stamp 9 ms arrives 5 ms after it was stamped
    for s in order:
        arrival[s] = s * MS + late_stamps.get(s, MS // 2)
        sampler.add(s * MS, [float(s)], [1.0], now_ns=arrival[s])
    counts = sampler.finish()
    assert counts['duplicates'] == 1 and counts['out_of_order'] == 1
    assert counts['received'] == len(order) and counts['used'] == len(order) - 2
    # the dropped 4 ms message left grid point 4 interpolated across 3..5 ms (exactly, q linear)
    assert sampler.q[4, 0] == pytest.approx(4.0, abs=1e-12) and sampler.gap_ns[4] == 2 * MS
    # grid point 9 waits for the 9 ms message, 5 ms after it was due (> 2 ms); the others 0.5
    assert counts['late'] == 1 and list(np.nonzero(sampler.late)[0]) == [9]
    assert counts['missing'] == 0 and sampler.valid_for_learning
    assert counts['period_p50_ns'] == MS and counts['period_max_ns'] == 2 * MS
    assert counts['delay_p50_ns'] == MS // 2 and counts['delay_max_ns'] == 5 * MS


def test_an_old_duplicate_is_a_duplicate_not_out_of_order():
    sampler = GridSampler(0, MS, 10, 1)
    for s in (0, 1, 2, 3):
        sampler.add(s * MS, [0.0], [0.0])
    sampler.add(1 * MS, [0.0], [0.0])
    assert sampler.counts()['duplicates'] == 1 and sampler.counts()['out_of_order'] == 0


def test_a_backwards_jump_invalidates_the_trial():
    sampler = GridSampler(10_000 * MS, MS, 100, 1, backwards_ns=50 * MS)
    for s in range(10_000, 10_030):
        sampler.add(s * MS, [0.0], [0.0])
    assert sampler.add(9_999 * MS, [0.0], [0.0]) == []           # 30 ms back: out of order
    assert sampler.reason is None
    assert sampler.add(5 * MS, [0.0], [0.0]) == []          # sim time restarted
    assert re.match(r'joint_states stamp jumped back 10\.02\d* s .*restarted; trial invalid at '
                    r'grid point 30', sampler.reason)
    assert sampler.add(10_031 * MS, [0.0], [0.0]) == []     # nothing is used after it
    counts = sampler.finish()
    assert counts['backwards_jumps'] == 1 and counts['out_of_order'] == 1
    assert counts['ignored'] == 1 and counts['missing'] == 70
    assert not sampler.valid_for_learning


def test_faulty_stream_is_counted_exactly_and_stays_accurate():
    """250 Hz with jitter, drops, duplicates and swapped pairs, on a 1 ms grid."""
    rng = np.random.default_rng(7)
    period = 4 * MS
    base = 1_000 * MS + period * np.arange(600)
    stamps = base + rng.integers(-300_000, 300_000, base.size)       # +-0.3 ms jitter
    w = 2.0 * np.pi * 2.0
    msgs = [(int(s), np.sin(w * s * 1e-9), w * np.cos(w * s * 1e-9)) for s in stamps]
    drop = set(rng.choice(np.arange(5, 590), 12, replace=False).tolist())
    kept = [m for i, m in enumerate(msgs) if i not in drop]
    stream, dups, swaps, i = [], 0, 0, 0
    while i < len(kept):
        if i + 1 < len(kept) and i > 3 and rng.random() < 0.02:
            stream += [kept[i + 1], kept[i]]        # the older one arrives second
            swaps += 1
            i += 2
            continue
        stream.append(kept[i])
        if rng.random() < 0.02:
            stream.append(kept[i])
            dups += 1
        i += 1
    start = 1_010 * MS
    n = 2_300
    sampler = GridSampler(start, MS, n, 1, max_gap_ns=5 * period)
    resolved = []
    for s, q, dq in stream:
        resolved += sampler.add(s, [q], [dq], now_ns=s + MS)
    counts = sampler.finish()
    assert counts['duplicates'] == dups and counts['out_of_order'] == swaps
    assert dups > 0 and swaps > 0
    assert counts['missing'] == 0 and sampler.valid_for_learning
    assert [p.k for p in resolved] == list(range(n))          # every point once, in order
    t = (start + MS * np.arange(n)) * 1e-9
    # within the Hermite bound h^4/384 max|q''''| of the widest bracket used
    h = sampler.gap_ns.max() * 1e-9
    assert 2 * period < sampler.gap_ns.max() < 5 * period
    assert np.max(np.abs(sampler.q[:, 0] - np.sin(w * t))) <= h ** 4 / 384 * w ** 4
    assert counts['period_p50_ns'] == pytest.approx(period, rel=0.1)


def test_latest_is_the_newest_measurement_not_after_a_tick():
    sampler = GridSampler(0, MS, 10, 1)
    assert sampler.latest() is None
    for s in (0, 3, 6):
        sampler.add(s * MS, [float(s)], [0.0])
    assert sampler.latest().stamp_ns == 6 * MS
    assert sampler.latest(5 * MS).stamp_ns == 3 * MS       # never the future one at 6 ms
    assert sampler.latest(6 * MS).q[0] == 6.0
    assert sampler.latest(-1) is None


def test_bad_messages_are_refused_with_the_reason_and_change_nothing():
    sampler = GridSampler(0, MS, 10, 2, joint_names=('shoulder', 'elbow'))
    sampler.add(0, [0.0, 0.0], [0.0, 0.0])
    before = sampler.counts()
    with pytest.raises(IlcValueError, match='joint_states velocity of elbow is nan'):
        sampler.add(MS, [0.0, 0.0], [0.0, np.nan])
    with pytest.raises(IlcValueError, match='position has 3 values, expected 2'):
        sampler.add(MS, [0.0, 0.0, 0.0], [0.0, 0.0])
    with pytest.raises(IlcValueError, match='integer number of nanoseconds'):
        sampler.add(1.5, [0.0, 0.0], [0.0, 0.0])
    with pytest.raises(IlcValueError, match='not numeric'):
        sampler.add(MS, ['a', 0.0], [0.0, 0.0])
    assert str(sampler.counts()) == str(before)          # (NaN timing figures compare)


@pytest.mark.parametrize('kwargs, match', [
    ({'dt_ns': 0}, 'dt_ns must be > 0'),
    ({'n_samples': 0}, 'n_samples must be an integer >= 1'),
    ({'velocity': 'cubic'}, 'velocity must be one of'),
    ({'max_gap_ns': -1}, 'max_gap_ns must be > 0'),
    ({'latency_ns': -5}, 'latency_ns must be >= 0'),
    ({'joint_names': ('a',)}, '1 joint names for 2 joints'),
    ({'start_ns': 0.5}, 'start_ns must be an integer'),
])
def test_sampler_configuration_is_checked(kwargs, match):
    args = {'start_ns': 0, 'dt_ns': MS, 'n_samples': 5, 'n_joints': 2}
    args.update(kwargs)
    with pytest.raises(IlcConfigError, match=match):
        GridSampler(**args)


def test_joint_order_matches_names_in_any_order():
    order = JointOrder(['a', 'b', 'c'])
    q, dq = order.pick(['x', 'c', 'a', 'b'], [np.nan, 3.0, 1.0, 2.0], [9.0, 30.0, 10.0, 20.0])
    np.testing.assert_array_equal(q, [1.0, 2.0, 3.0])       # NaN in an ignored joint is fine
    np.testing.assert_array_equal(dq, [10.0, 20.0, 30.0])
    with pytest.raises(IlcValueError, match=r'joint_states lacks b \(it has: a, c\)'):
        order.pick(['a', 'c'], [0, 0], [0, 0])
    with pytest.raises(IlcValueError, match='3 names but 2 velocity values'):
        order.pick(['a', 'b', 'c'], [0, 0, 0], [0, 0])
    with pytest.raises(IlcValueError, match='3 names but 0 velocity values'):
        order.pick(['a', 'b', 'c'], [0, 0, 0], [])
    with pytest.raises(IlcValueError, match='position of b is inf'):
        order.pick(['a', 'b', 'c'], [0, np.inf, 0], [0, 0, 0])
    with pytest.raises(IlcValueError, match='names repeat'):
        order.pick(['a', 'a', 'b', 'c'], [0] * 4, [0] * 4)
    with pytest.raises(IlcConfigError, match='joints repeat'):
        JointOrder(['a', 'a'])


# =============================================================================== homing
def run_homing(homing, plant, t_max, t0=0.0):
    """Drive a homing at 1 kHz; returns (steps, max tracking error during the move)."""
    homing.begin(t0, plant.q, plant.dq)
    steps, worst = 0, 0.0
    while homing.state not in ('settled', 'failed'):
        t = t0 + steps * DT
        assert t - t0 <= t_max, f'homing neither settled nor failed by {t_max} s'
        tau = homing.command(t, plant.q, plant.dq)
        assert np.all(np.abs(tau) <= plant.torque_limits)
        worst = max(worst, float(np.max(np.abs(homing.desired(t)[0] - plant.q))))
        plant.step(tau)
        steps += 1
    return steps, worst


def test_quintic_and_its_duration():
    q0, q1, T = np.array([0.0, 1.0]), np.array([2.0, 0.5]), 1.5
    q, dq, ddq = quintic(q0, q1, T, 0.0)
    np.testing.assert_array_equal(q, q0)
    np.testing.assert_array_equal(dq, 0.0) and np.testing.assert_array_equal(ddq, 0.0)
    q, dq, ddq = quintic(q0, q1, T, T)
    np.testing.assert_array_equal(q, q1)
    q, dq, ddq = quintic(q0, q1, T, T / 2)
    np.testing.assert_allclose(q, (q0 + q1) / 2, atol=1e-15)
    np.testing.assert_allclose(dq, 15 / 8 * (q1 - q0) / T, atol=1e-14)   # the peak speed
    t = np.linspace(0, T, 20001)
    acc = np.array([quintic(q0, q1, T, ti)[2] for ti in t[::10]])
    assert np.max(np.abs(acc[:, 0])) == pytest.approx(10 / np.sqrt(3) * 2 / T ** 2, rel=1e-4)
    # duration: the binding limit reaches its fraction exactly
    T = move_duration([1.0, 0.1], np.array([1.0, 1.0]), np.array([np.inf, np.inf]))
    assert T == pytest.approx(15 / 8)
    T = move_duration([1.0, 0.1], np.array([np.inf, np.inf]), np.array([2.0, 2.0]), 0.2)
    assert T == pytest.approx(np.sqrt(10 / np.sqrt(3) / 2.0))
    assert move_duration([0.0], np.array([np.inf]), np.array([np.inf]), 0.3) == 0.3


def test_homing_settles_from_random_starts():
    arm = puma_arm()
    q_start = np.array([0.3, -0.6, 0.9])
    kp, kd = sized_pd(arm, q_start, bandwidth=3.0, damping=1.0)
    rng = np.random.default_rng(11)
    report = []
    for _ in range(4):
        q0 = rng.uniform(0.9 * LOWER, 0.9 * UPPER)
        plant = plant_for(arm, q0)
        homing = Homing(arm, q_start, kp, kd, velocity_fraction=0.5, acceleration_fraction=0.5,
                        pos_tol=2e-3, vel_tol=1e-2, settle_time=0.3, timeout=3.0)
        run_homing(homing, plant, t_max=20.0)
        assert homing.state == 'settled', homing.reason
        assert np.all(np.abs(plant.q - q_start) <= 2e-3) and np.all(np.abs(plant.dq) <= 1e-2)
        # the path respected its fraction of the limits
        t = np.linspace(0.0, homing.duration, 400)
        speeds = np.array([np.abs(homing.desired(ti)[1]) for ti in t])
        assert np.all(speeds <= 0.5 * arm.velocity_limits + 1e-9)
        assert homing.settle_duration <= homing.duration + 0.3 + 0.5
        report.append((homing.duration, homing.settle_duration))
    print('homing (move s, settled s):', [(round(a, 2), round(b, 2)) for a, b in report])


def test_homing_at_250_hz_on_a_state_one_period_old():
    """A ROS loop: the command held 4 ms, computed from the previous period's measurement."""
    arm = puma_arm()
    q_start = np.array([0.3, -0.6, 0.9])
    kp, kd = sized_pd(arm, q_start, bandwidth=3.0)
    plant = ManipulatorPlant(arm.model, arm.effort_limits, 4e-3, substeps=4)
    plant.reset([-1.5, 1.2, -0.4], np.zeros(3))
    homing = Homing(arm, q_start, kp, kd, velocity_fraction=0.5, acceleration_fraction=0.5,
                    settle_time=0.3, timeout=3.0)
    homing.begin(0.0, plant.q, plant.dq)
    old = (plant.q.copy(), plant.dq.copy())
    for k in range(3000):
        tau = homing.command(k * 4e-3, *old)
        old = (plant.q.copy(), plant.dq.copy())
        plant.step(tau)
        if homing.state in ('settled', 'failed'):
            break
    assert homing.state == 'settled', homing.reason
    assert np.all(np.abs(plant.q - q_start) <= 2e-3)


def test_a_start_already_there_skips_the_move():
    arm = puma_arm()
    q_start = np.array([0.1, 0.2, 0.3])
    kp, kd = sized_pd(arm, q_start)
    plant = plant_for(arm, q_start)
    homing = Homing(arm, q_start, kp, kd, settle_time=0.2)
    steps, _ = run_homing(homing, plant, t_max=1.0)
    assert homing.duration == 0.0 and homing.state == 'settled'
    assert steps == pytest.approx(200, abs=2)


def test_a_robot_too_weak_to_hold_fails_with_the_reason():
    weak = np.array([97.6, 5.0, 89.4])             # joint2 cannot hold its ~30 N m of gravity
    arm = puma_arm(effort_limits=weak)
    q_start = np.array([0.0, 0.0, 0.0])
    kp, kd = sized_pd(arm, q_start, bandwidth=3.0)
    plant = plant_for(arm, q_start)
    homing = Homing(arm, q_start, kp, kd, timeout=1.0, settle_time=0.2)
    steps, _ = run_homing(homing, plant, t_max=2.0)
    assert homing.state == 'failed'
    assert steps * DT == pytest.approx(homing.duration + 1.0, abs=3 * DT)
    assert re.fullmatch(r'joint2 did not settle within 1 s: [0-9.e+-]+ rad from the start, moving'
                        r' at [0-9.e+-]+ rad/s \(tolerances 0.002 rad, 0.01 rad/s\); effort at '
                        r'its 5 N m limit', homing.reason), homing.reason
    tau = homing.command(steps * DT, plant.q, plant.dq)       # still a bounded command
    assert np.all(np.abs(tau) <= weak)


def test_model_mismatch_needs_the_integral_to_settle():
    arm = puma_arm()                                  # the controller's model: no payload
    heavy = build_model(5.0)                          # the robot carries 5 kg
    q_start = np.array([0.0, -0.3, 0.5])
    kp, kd = sized_pd(arm, q_start, bandwidth=3.0)
    outcomes = {}
    for ki in (0.0, 0.2 * 2 * np.pi * 3.0 * kp):      # ki = kp w / 5, well inside 2 zeta w kp
        plant = ManipulatorPlant(heavy, arm.effort_limits, DT)
        plant.reset(q_start + np.array([0.2, 0.2, -0.2]), np.zeros(3))
        homing = Homing(arm, q_start, kp, kd, ki=ki, timeout=2.0, settle_time=0.2)
        run_homing(homing, plant, t_max=10.0)
        outcomes[bool(np.any(ki > 0))] = (homing.state, homing.reason)
    assert outcomes[False][0] == 'failed' and 'rad from the start' in outcomes[False][1]
    assert outcomes[True][0] == 'settled'


def test_an_arm_without_what_is_needed_is_refused():
    good = puma_arm()
    for change, match in (({'model': None}, 'the arm has no Pinocchio model'),
                          ({'effort_limits': None}, 'the arm has no effort_limits'),
                          ({'upper': [1.0, 1.0]}, 'arm upper must have 3 values; got 2'),
                          ({'effort_limits': [1.0, np.inf, 1.0]}, 'effort_limits must be finite'),
                          ({'lower': [0.0, 2.0, 0.0], 'upper': [1.0, 1.0, 1.0]},
                           'joint2 has lower limit 2.0 above its upper limit 1.0'),
                          ({'joint_names': ('a', 'b')}, 'names 2 joints for 3')):
        arm = SimpleNamespace(**{**vars(good), **change})
        for build in (lambda: Homing(arm, np.zeros(3), 1.0, 1.0),
                      lambda: HoldPosition(arm, np.zeros(3), 1.0, 1.0),
                      lambda: JtcEmulator(arm, 1.0, 1.0)):
            with pytest.raises(IlcConfigError, match=match):
                build()
    # pinocchio's "no limit" (DBL_MAX) reads as infinite
    unlimited = SimpleNamespace(**{**vars(good), 'velocity_limits': good.model.velocityLimit})
    homing = Homing(unlimited, np.zeros(3), 1.0, 1.0, min_duration=0.0)
    assert np.all(np.isinf(homing.dyn.velocity_limits))


def test_homing_input_is_checked():
    arm = puma_arm()
    with pytest.raises(IlcConfigError, match=r'the start of joint2 is 2.5, outside its limits'):
        Homing(arm, [0.0, 2.5, 0.0], 1.0, 1.0)
    with pytest.raises(IlcConfigError, match='q_start of joint3 is nan'):
        Homing(arm, [0.0, 0.0, np.nan], 1.0, 1.0)
    with pytest.raises(IlcConfigError, match='kp of joint2 must be finite and > 0'):
        Homing(arm, [0.0, 0.0, 0.0], [1.0, -1.0, 1.0], 1.0)
    with pytest.raises(IlcConfigError, match='velocity_fraction must lie in'):
        Homing(arm, [0.0, 0.0, 0.0], 1.0, 1.0, velocity_fraction=1.5)
    with pytest.raises(IlcConfigError, match='timeout must be finite and > 0'):
        Homing(arm, [0.0, 0.0, 0.0], 1.0, 1.0, timeout=0.0)
    with pytest.raises(IlcConfigError, match='effort_limits of joint1 must be > 0'):
        Homing(puma_arm(effort_limits=[0.0, 1.0, 1.0]), [0.0, 0.0, 0.0], 1.0, 1.0)
    homing = Homing(arm, [0.0, 0.0, 0.0], 1.0, 1.0)
    with pytest.raises(IlcValueError, match='begin'):
        homing.command(0.0, np.zeros(3), np.zeros(3))
    homing.begin(0.0, np.zeros(3), np.zeros(3))
    with pytest.raises(IlcValueError, match='homing: velocity has 2 values, expected 3'):
        homing.command(0.0, np.zeros(3), np.zeros(2))
    with pytest.raises(IlcValueError, match='homing: position of joint1 is nan'):
        homing.command(0.0, [np.nan, 0, 0], np.zeros(3))


# =============================================================================== hold
def test_hold_position_holds_the_arm_against_gravity():
    arm = puma_arm()
    q_hold = np.array([0.4, -0.7, 1.1])
    kp, kd = sized_pd(arm, q_hold)
    hold = make_hold('hold_position', arm, q_hold, kp, kd)
    assert isinstance(hold, HoldPosition)
    plant = plant_for(arm, q_hold)
    for _ in range(1000):
        plant.step(hold.command(plant.q, plant.dq))
    assert np.max(np.abs(plant.q - q_hold)) < 1e-9
    # and it brings a displaced arm back
    plant.reset(q_hold + 0.05, np.zeros(3))
    for _ in range(2000):
        plant.step(hold.command(plant.q, plant.dq))
    assert np.max(np.abs(plant.q - q_hold)) < 1e-4
    with pytest.raises(IlcValueError, match='hold: velocity of joint2 is nan'):
        hold.command(q_hold, [0.0, np.nan, 0.0])
    with pytest.raises(IlcConfigError, match='hold: q_hold of joint1 is nan'):
        HoldPosition(arm, [np.nan, 0, 0], kp, kd)


def test_zero_effort_and_unknown_behaviour():
    arm = puma_arm()
    zero = make_hold('zero_effort', arm, [np.nan] * 3, None, None)     # reads no state
    assert isinstance(zero, ZeroEffort)
    np.testing.assert_array_equal(zero.command([np.nan] * 3, None), np.zeros(3))
    with pytest.raises(IlcConfigError, match="hold behaviour must be one of .* got 'brake'"):
        make_hold('brake', arm, np.zeros(3), 1.0, 1.0)


def test_stale_input_watchdog():
    watch = StaleInput(0.5)
    assert not watch.stale(100.0) and watch.age(100.0) is None      # nothing yet
    watch.feed(10.0)
    assert not watch.stale(10.5) and watch.stale(10.5001)
    assert watch.age(10.25) == pytest.approx(0.25)
    watch.feed(11.0)
    assert not watch.stale(11.4)
    assert watch.age(3.0) == 0.0 and not watch.stale(3.0)           # clock ran backwards
    never = StaleInput(1.0, start=5.0)
    assert not never.stale(6.0) and never.stale(6.01)               # never came
    with pytest.raises(IlcConfigError, match='timeout_s must be > 0'):
        StaleInput(0.0)
    with pytest.raises(IlcValueError, match='now must be finite'):
        watch.feed(float('nan'))


# =============================================================================== JTC
class P:
    def __init__(self, positions, velocities=None, accelerations=None):
        as_arr = (lambda x: None if x is None else np.array(x, dtype=float))
        self.positions, self.velocities = as_arr(positions), as_arr(velocities)
        self.accelerations = as_arr(accelerations)


def test_interpolation_by_hand():
    # linear: positions only
    q, dq, ddq = interpolate_between_points(0.0, P([0.0]), 2.0, P([1.0]), 0.5)
    assert (q[0], dq[0], ddq[0]) == (0.25, 0.5, 0.0)
    # cubic Hermite: from 0 with velocity 1 to 1 at rest over 1 s, half-way
    q, dq, ddq = interpolate_between_points(0.0, P([0.0], [1.0]), 1.0, P([1.0], [0.0]), 0.5)
    assert (q[0], dq[0], ddq[0]) == (0.625, 1.25, -1.0)
    # quintic rest to rest over 1 s: 10t^3 - 15t^4 + 6t^5
    a, b = P([0.0], [0.0], [0.0]), P([1.0], [0.0], [0.0])
    q, dq, ddq = interpolate_between_points(0.0, a, 1.0, b, 0.5)
    assert (q[0], dq[0], ddq[0]) == (0.5, 1.875, 0.0)
    q, dq, ddq = interpolate_between_points(0.0, a, 1.0, b, 0.25)
    assert q[0] == pytest.approx(10 / 64 - 15 / 256 + 6 / 1024, abs=1e-15)
    # velocities on one side only: linear (the degree needs both ends)
    q, dq, _ = interpolate_between_points(0.0, P([0.0], [5.0]), 1.0, P([1.0]), 0.5)
    assert (q[0], dq[0]) == (0.5, 1.0)
    # outside the segment: clamped to its end, linear
    q, dq, _ = interpolate_between_points(0.0, P([0.0], [1.0]), 1.0, P([1.0], [0.0]), 3.0)
    assert (q[0], dq[0]) == (1.0, 1.0)


def test_splines_meet_their_boundary_conditions():
    rng = np.random.default_rng(5)
    for _ in range(20):
        p, v, acc = rng.normal(size=(3, 2, 4))
        T = rng.uniform(0.05, 2.0)
        a, b = P(p[0], v[0], acc[0]), P(p[1], v[1], acc[1])
        for state_a, state_b, order in ((P(p[0], v[0]), P(p[1], v[1]), 2), (a, b, 3)):
            for t, s in ((0.0, 0), (T, 1)):
                got = interpolate_between_points(0.0, state_a, T, state_b, t)
                want = (p[s], v[s], acc[s])
                for d in range(order):
                    if order == 2 and d == 2:
                        continue
                    np.testing.assert_allclose(got[d], want[d], atol=1e-8 * max(1, T ** -2))


def jtc_for(arm=None, **kwargs):
    arm = arm or puma_arm()
    return JtcEmulator(arm, kwargs.pop('kp', 100.0), kwargs.pop('kd', 10.0), **kwargs)


def test_jtc_samples_hold_the_last_point_after_the_end():
    jtc = jtc_for()
    times = [0.0, 1.0, 2.0]
    pos = [[0, 0, 0], [1, 2, 3], [2, 2, 2]]
    vel = [[0, 0, 0], [1, 0, -1], [0, 0, 0]]
    jtc.set_trajectory(0.0, times, pos, vel)
    assert jtc.end_time is None                       # starts at the first sample
    q, dq, _ = jtc.desired(10.0, np.zeros(3), np.zeros(3))
    assert jtc.start_time == 10.0 and jtc.end_time == 12.0
    np.testing.assert_array_equal(q, [0, 0, 0])
    q, dq, _ = jtc.desired(10.5)
    want = interpolate_between_points(0.0, P(pos[0], vel[0]), 1.0, P(pos[1], vel[1]), 0.5)
    np.testing.assert_array_equal(q, want[0])
    q, dq, _ = jtc.desired(11.0)                     # exactly at a point: the next segment
    np.testing.assert_allclose(q, pos[1], atol=1e-15)
    np.testing.assert_allclose(dq, vel[1], atol=1e-15)
    assert not jtc.done(11.999) and jtc.done(12.0)
    for t in (12.0, 12.5, 100.0):
        q, dq, ddq = jtc.desired(t)
        np.testing.assert_array_equal(q, pos[2])
        np.testing.assert_array_equal(dq, 0.0) and np.testing.assert_array_equal(ddq, 0.0)


def test_jtc_interpolates_from_the_current_state_to_a_future_first_point():
    jtc = jtc_for()
    q_now, dq_now = np.array([0.0, 0.5, 0.0]), np.array([1.0, 0.0, 0.0])
    jtc.set_trajectory(5.0, [1.0, 2.0], [[1.0, 0.5, 0.0], [1.0, 0.5, 0.0]],
                       [[0.0] * 3, [0.0] * 3])
    q, dq, _ = jtc.desired(5.0, q_now, dq_now)       # first sample: the point before
    np.testing.assert_array_equal(q, q_now)
    q, dq, _ = jtc.desired(5.5)
    assert q[0] == 0.625 and dq[0] == 1.25            # the cubic through (0, 1) -> (1, 0)
    q, _, _ = jtc.desired(6.0)
    np.testing.assert_allclose(q, [1.0, 0.5, 0.0], atol=1e-15)


def test_jtc_holds_its_first_position_before_any_trajectory():
    jtc = jtc_for()
    q0 = np.array([0.2, -0.1, 0.3])
    jtc.effort(1.0, q0, np.zeros(3))
    q, dq, _ = jtc.desired(50.0)
    np.testing.assert_array_equal(q, q0) and np.testing.assert_array_equal(dq, 0.0)


def test_jtc_drive_effort_tracks_the_lookahead_sample_with_gravity():
    arm = puma_arm()
    jtc = JtcEmulator(arm, [100.0, 200.0, 50.0], [10.0, 20.0, 5.0], lookahead=2e-3)
    jtc.set_trajectory(0.0, [0.0, 1.0], [[0, 0, 0], [1, 1, 1]], [[0, 0, 0], [0, 0, 0]])
    q, dq = np.array([0.0, 0.1, 0.0]), np.array([0.0, 0.0, 0.2])
    jtc.effort(0.0, q, dq)
    tau = jtc.effort(0.3, q, dq)
    q_c, dq_c, _ = jtc.desired(0.302)
    g = ilc_gravity(arm, q)
    np.testing.assert_allclose(tau, np.clip(g + jtc.kp * (q_c - q) + jtc.kd * (dq_c - dq),
                                            -arm.effort_limits, arm.effort_limits), atol=1e-12)


def ilc_gravity(arm, q):
    import pinocchio as pin
    return pin.computeGeneralizedGravity(arm.model, arm.model.createData(), q).copy()


def test_jtc_refuses_what_the_controller_refuses():
    jtc = jtc_for()
    ok_pos = [[0, 0, 0], [1, 1, 1]]
    with pytest.raises(IlcValueError, match='time between points 0 and 1 is not strictly'):
        jtc.set_trajectory(0.0, [1.0, 1.0], ok_pos)
    with pytest.raises(IlcValueError, match='velocity of the last trajectory point of joint '
                                            'joint2 is not zero'):
        jtc.set_trajectory(0.0, [0.0, 1.0], ok_pos, [[0, 0, 0], [0, 0.1, 0]])
    jtc_ok = jtc_for(allow_nonzero_velocity_at_trajectory_end=True)
    jtc_ok.set_trajectory(0.0, [0.0, 1.0], ok_pos, [[0, 0, 0], [0, 0.1, 0]])
    jtc.set_trajectory(0.0, [0.0, 1.0], ok_pos, [[0, 0, 0], [0, FLOAT_EPSILON, 0]])
    with pytest.raises(IlcValueError, match='accelerations given without velocities'):
        jtc.set_trajectory(0.0, [0.0, 1.0], ok_pos, accelerations=ok_pos)
    with pytest.raises(IlcValueError, match='positions of point 1, joint joint3, is nan'):
        jtc.set_trajectory(0.0, [0.0, 1.0], [[0, 0, 0], [1, 1, np.nan]])
    with pytest.raises(IlcValueError, match='positions must be 2 rows of 3 values'):
        jtc.set_trajectory(0.0, [0.0, 1.0], [[0, 0], [1, 1]])
    with pytest.raises(IlcValueError, match='no points'):
        jtc.set_trajectory(0.0, [], np.zeros((0, 3)))
    with pytest.raises(IlcValueError, match="joint wrist doesn't match"):
        jtc.set_trajectory(0.0, [0.0], [[0, 0, 0]], joint_names=['joint1', 'wrist', 'joint3'])
    with pytest.raises(IlcValueError, match='ends in the past'):
        jtc.set_trajectory(3.0, [0.0, 1.0], ok_pos, now=5.0)
    with pytest.raises(IlcValueError, match='needs the current state'):
        jtc.set_trajectory(0.0, [1.0, 2.0], ok_pos)
        jtc.desired(0.0)
    with pytest.raises(IlcConfigError, match='lookahead must be >= 0'):
        jtc_for(lookahead=-1.0)
    with pytest.raises(IlcValueError, match='JTC: position of joint2 is nan'):
        jtc_for().effort(0.0, [0.0, np.nan, 0.0], np.zeros(3))
    with pytest.raises(IlcValueError, match='JTC: velocity has 2 values, expected 3'):
        jtc_for().effort(0.0, np.zeros(3), np.zeros(2))


def test_jtc_reorders_the_message_joints():
    jtc = jtc_for()
    jtc.set_trajectory(0.0, [0.0], [[3.0, 1.0, 2.0]], joint_names=['joint3', 'joint1', 'joint2'])
    q, _, _ = jtc.desired(1.0)
    np.testing.assert_array_equal(q, [1.0, 2.0, 3.0])


# =============================================================================== reference ILC
def smooth_reference(dt=1e-3, tf=1.0, q0=(0.0, -0.5, 0.8), amp=(0.6, 0.4, -0.5)):
    """q0 + amp (1 - cos(2 pi t / tf)) / 2: at rest at both ends."""
    t = np.arange(int(round(tf / dt)) + 1)[:, None] * dt
    w = 2.0 * np.pi / tf
    q0, amp = np.array(q0), np.array(amp)
    return Reference(dt=dt, q=q0 + amp * (1 - np.cos(w * t)) / 2, dq=amp * w * np.sin(w * t) / 2,
                     ddq=amp * w * w * np.cos(w * t) / 2)


def test_reference_law_arithmetic():
    ref = smooth_reference(dt=0.01, tf=0.1)
    ilc = ReferenceIlc(ref, [1.0, 0.5, 0.25], shift=2)
    pos0, vel0 = ilc.commanded(0)
    np.testing.assert_array_equal(pos0, ref.q)
    assert np.all(vel0[-1] == 0.0)
    rng = np.random.default_rng(2)
    measured = ref.q + 0.01 * rng.normal(size=ref.q.shape)
    figures = ilc.learn(measured)
    e = ref.q - measured
    pos1, vel1 = ilc.commanded()
    np.testing.assert_allclose(pos1, ref.q + np.array([1.0, 0.5, 0.25]) * shift_rows(e, 2),
                               atol=1e-15)
    offset = pos1 - ref.q
    want_vel = ref.dq + np.gradient(offset, 0.01, axis=0)
    want_vel[-1] = 0.0
    np.testing.assert_allclose(vel1, want_vel, atol=1e-12)
    assert figures['iteration'] == 0 and ilc.iteration == 1
    assert figures['rms_e'] == pytest.approx(np.sqrt(np.mean(e ** 2)))
    np.testing.assert_array_equal(ilc.commanded(0)[0], pos0)        # history kept
    # r_{i+1} = r_i + L e_i: a second trial adds to the first
    ilc.learn(measured)
    np.testing.assert_allclose(ilc.commanded()[0] - ref.q, 2 * offset, atol=1e-15)


def test_learned_velocity_rule_and_filter_on_the_offset_only():
    ref = smooth_reference(dt=1e-3, tf=0.5)
    ilc = ReferenceIlc(ref, 1.0, shift=0, q_filter=ZeroPhaseLowpass(20.0, 1e-3),
                       velocity='learned')
    with pytest.raises(IlcValueError, match='needs the measured velocities'):
        ilc.learn(ref.q)
    ilc.learn(ref.q, ref.dq)                    # a perfect trial: nothing to learn
    pos, vel = ilc.commanded()
    np.testing.assert_allclose(pos, ref.q, atol=1e-15)     # the filter never touches q_d
    np.testing.assert_allclose(vel[:-1], ref.dq[:-1], atol=1e-15)
    ilc.learn(ref.q, ref.dq - 0.1)
    _, vel = ilc.commanded()
    np.testing.assert_allclose(vel[100:-100], ref.dq[100:-100] + 0.1, atol=1e-6)


def test_missing_samples_are_never_learned_from():
    ref = smooth_reference(dt=0.01, tf=0.2)
    ilc = ReferenceIlc(ref, 0.5)
    measured = ref.q.copy()
    measured[7, 1] = np.nan
    with pytest.raises(IlcValueError, match='measured q of joint2 at sample 7 is nan'):
        ilc.learn(measured)
    assert ilc.iteration == 0
    with pytest.raises(IlcValueError, match='must have shape'):
        ilc.learn(ref.q[:-1])


@pytest.mark.parametrize('kwargs, match', [
    ({'gain': 1.5}, 'gain of joint1 must lie in'),
    ({'gain': [0.5, 0.0, 0.5]}, 'gain of joint2 must lie in'),
    ({'shift': -1}, 'shift must be an integer'),
    ({'velocity': 'spline'}, 'velocity must be one of'),
    ({'q_filter': ZeroPhaseLowpass(5.0, 0.002)}, 'Q-filter is for dt = 0.002'),
])
def test_reference_ilc_configuration_is_checked(kwargs, match):
    args = {'gain': 0.5}
    args.update(kwargs)
    with pytest.raises(IlcConfigError, match=match):
        ReferenceIlc(smooth_reference(dt=0.01, tf=0.2), **args)


def test_a_reference_that_ends_moving_needs_rest_at_end_off():
    t = np.arange(11)[:, None] * 0.01
    ref = Reference(dt=0.01, q=t * [1.0, 0, 0], dq=np.ones((11, 1)) * [1.0, 0, 0],
                    ddq=np.zeros((11, 3)))
    with pytest.raises(IlcConfigError, match='ends moving .joint1 at 1 rad/s'):
        ReferenceIlc(ref, 0.5)
    ReferenceIlc(ref, 0.5, rest_at_end=False)


def test_memory_round_trip_and_refusal(tmp_path):
    ref = smooth_reference(dt=0.01, tf=0.2)
    ilc = ReferenceIlc(ref, 0.5, shift=1)
    for i in range(3):
        ilc.learn(ref.q + 0.01 * (i + 1))
    path = tmp_path / 'mem.npz'
    write_arrays_atomic(path, ilc.memory_arrays())
    again = ReferenceIlc(ref, 0.5, shift=1)
    again.load_memory(read_arrays_checked(path, MEMORY_VERSION))
    assert again.iteration == 3 and again.rms_e == ilc.rms_e
    for i in range(4):
        np.testing.assert_array_equal(again.commanded(i)[0], ilc.commanded(i)[0])
    other = ReferenceIlc(smooth_reference(dt=0.01, tf=0.2, amp=(0.1, 0.1, 0.1)), 0.5)
    with pytest.raises(MemoryFileError, match='another trajectory'):
        other.load_memory(ilc.memory_arrays())
    with pytest.raises(MemoryFileError, match='incomplete'):
        other.load_memory({'format_version': np.array(MEMORY_VERSION)})


def test_subsample_keeps_the_last_point():
    pos = np.arange(11.0)[:, None] * [1.0, 2.0]
    vel = np.ones((11, 2))
    times, p, v = subsample(pos, vel, 4, 0.01)
    np.testing.assert_allclose(times, [0.0, 0.04, 0.08, 0.10])
    np.testing.assert_array_equal(p[:, 0], [0, 4, 8, 10])
    times, p, _ = subsample(pos, vel, 1, 0.01)
    assert len(times) == 11
    with pytest.raises(IlcValueError, match='stride must be an integer >= 1'):
        subsample(pos, vel, 0, 0.01)
    with pytest.raises(IlcValueError, match='NaN'):
        subsample(pos * np.nan, vel, 2, 0.01)


def run_jtc_trial(arm, jtc, ref, times, positions, velocities, t0=10.0):
    """One trial of the emulated position-controlled robot; returns q on the grid."""
    plant = plant_for(arm, ref.q[0])
    jtc.set_trajectory(0.0, times, positions, velocities)
    measured = np.empty_like(ref.q)
    measured[0] = plant.q
    for k in range(ref.n_samples - 1):
        plant.step(jtc.effort(t0 + k * ref.dt, plant.q, plant.dq))
        measured[k + 1] = plant.q
    return measured


def test_reference_learning_removes_the_lag_of_an_emulated_jtc():
    """The jtc route end to end: JTC splines + PD drive at 1 kHz, the reference learned."""
    arm = puma_arm()
    ref = smooth_reference(dt=1e-3, tf=1.0)
    kp, kd = sized_pd(arm, ref.q[0], bandwidth=4.0)
    jtc = JtcEmulator(arm, kp, kd, lookahead=1e-3)
    ilc = ReferenceIlc(ref, 1.0, shift=0)
    rms = []
    for _ in range(8):
        pos, vel = ilc.commanded()
        times, p, v = subsample(pos, vel, 10, ref.dt)          # a point every 10 ms
        rms.append(ilc.learn(run_jtc_trial(arm, jtc, ref, times, p, v))['rms_e'])
    ratio = np.array(rms) / rms[0]
    print('jtc route: rms error of trial 1 %.3g rad, ratios %s' % (rms[0], np.round(ratio, 4)))
    assert rms[0] > 1e-3                  # the drive lags: there is an error to remove
    assert ratio[-1] <= 0.05
    assert np.all(np.diff(rms) < 0)


def _session_setup(n_trials=6, t_f=1.0, dt=0.004):
    from ilc_ros.core.external.session import EffortSession, HomingSettings
    from ilc_ros.core.joint_space import JointGains, JointLearningController
    from ilc_ros.core.models.robot import load_arm
    from ilc_ros.core.trajectories import named_trajectory, sample
    arm = load_arm(robot='puma560')
    ref = sample(named_trajectory('kuc1991', arm.joint_names, duration=t_f), dt,
                 arm.joint_names)
    gains = JointGains.create([100.0, 200.0, 100.0], [30.0, 70.0, 30.0], [0.6] * 3, n=3)
    ctrl = JointLearningController(ref, gains)
    return arm, ref, EffortSession(arm, ctrl, n_trials, HomingSettings(timeout=5.0))


def _drive(arm, session, rate_hz=1000, tick_ns=4_000_000, delay_ns=300_000, t_end=120.0,
           drop=None, start_offset=0.2, jitter=None):
    """Run a 1 kHz robot (the Pinocchio plant) and the session ticking every 4 ms."""
    from ilc_ros.core.engines import make_plant
    period = int(1e9 / rate_hz)
    robot = make_plant(arm, 'pinocchio', period / 1e9, 1)
    robot.reset(session.ctrl.reference.q[0] + start_offset, np.zeros(arm.n))
    effort, t_ns, ends = np.zeros(arm.n), 0, []
    while session.phase not in ('holding', 'failed') and t_ns < t_end * 1e9:
        if drop is None or not drop(t_ns):
            session.on_state(t_ns, robot.q.copy(), robot.dq.copy(), now_ns=t_ns + 100_000)
        if t_ns % tick_ns == 0:
            e, events = session.tick(t_ns + delay_ns + (jitter() if jitter else 0))
            if e is not None:
                effort = e
            ends += [ev for ev in events if ev.kind == 'trial_end']
        robot.step(effort)
        t_ns += period
    return ends


def test_effort_session_homes_runs_and_learns_on_an_asynchronous_robot():
    """Homing from 0.2 rad off, 6 trials: each learned, the error shrinking >= 5x by trial 6."""
    arm, ref, session = _session_setup()
    ends = _drive(arm, session)
    assert session.phase == 'holding' and len(ends) == 6
    rms = [float(np.sqrt(np.mean(ev.values['record'].e ** 2))) for ev in ends]
    assert all(ev.message == 'complete' for ev in ends)
    assert rms[-1] < 0.2 * rms[0] and all(b < a for a, b in zip(rms, rms[1:])), rms


def test_every_trial_starts_on_the_timer_grid_whatever_a_callback_s_lateness():
    """t_0 - the timer's grid = whole periods - dt/4 in every trial, under 0-1.5 ms of lateness."""
    arm, ref, session = _session_setup(n_trials=4)
    rng = np.random.default_rng(7)
    starts = []

    def jitter():
        j = int(rng.integers(0, 1_500_000))
        if session.t0 is not None and session.t0 not in starts:
            starts.append(session.t0)
        return j
    ends = _drive(arm, session, jitter=jitter)
    assert len(ends) == 4 and all(ev.message == 'complete' for ev in ends)
    assert len(starts) == 4
    for t0 in starts:
        # the ticks' grid is 300 us after the robot's 4 ms grid; the earliest of a few hundred
        # homing ticks is within 20 us of it
        phase = (t0 - 300_000 + session.dt_ns // 4) % session.dt_ns
        assert min(phase, session.dt_ns - phase) < 20_000, t0
    assert len({(t0 - starts[0]) % session.dt_ns for t0 in starts}) == 1


def test_effort_session_does_not_learn_from_a_gap_and_fails_safely_when_states_stop():
    """A 30 ms hole in joint_states: that trial is not learned from; silence ends the run."""
    arm, ref, session = _session_setup(n_trials=3)
    first = {}

    def drop(t_ns):
        t0 = session.t0
        if session.phase == 'trial' and session.trial == 1 and t0 is not None:
            first.setdefault('t0', t0)
            return first['t0'] + 300_000_000 <= t_ns < first['t0'] + 330_000_000
        return False
    ends = _drive(arm, session, drop=drop)
    assert ends[0].message.startswith('aborted') and 'no measurements' in ends[0].message
    assert all(ev.message == 'complete' for ev in ends[1:])
    arm, ref, session = _session_setup(n_trials=3)
    ends = _drive(arm, session, drop=lambda t: t > 4e9)
    assert session.phase == 'failed' and 'joint_states stopped' in session.reason
    effort = session.tick(6e9)[0]
    assert effort is not None and np.all(np.isfinite(effort))   # held, never NaN


def test_a_paused_session_holds_and_a_resumed_one_homes_and_goes_on():
    """Paused in trial 2 (a lifecycle deactivate): not learned from, held; resumed: homed again."""
    from ilc_ros.core.engines import make_plant
    arm, ref, session = _session_setup(n_trials=3)
    robot = make_plant(arm, 'pinocchio', 0.001, 1)
    robot.reset(ref.q[0] + 0.2, np.zeros(arm.n))
    effort, ends, held = np.zeros(arm.n), [], []
    for step in range(120_000):
        t_ns = step * 1_000_000
        session.on_state(t_ns, robot.q.copy(), robot.dq.copy(), now_ns=t_ns + 100_000)
        if session.phase == 'trial' and session.trial == 2 and t_ns >= session.t0 + 400e6 \
                and not held:
            effort, events = session.pause(t_ns + 300_000, 'deactivated')
            ends += [ev for ev in events if ev.kind == 'trial_end']
            held.append((t_ns, robot.q.copy()))
        elif held and session.phase == 'paused' and t_ns >= held[0][0] + 2e9:
            q_paused = robot.q.copy()
            assert session.resume() and session.phase == 'waiting'
        if step % 4 == 0:
            e, events = session.tick(t_ns + 300_000)
            if e is not None:
                effort = e
            ends += [ev for ev in events if ev.kind == 'trial_end']
        robot.step(effort)
        if session.phase == 'holding':
            break
    assert [ev.message for ev in ends] == ['complete', 'aborted: deactivated', 'complete']
    assert session.trial == 3 and session.learned == 2 and session.aborted == 1
    # Held while paused: 2 s later the arm is where it was stopped (PD plus gravity).
    assert np.max(np.abs(q_paused - held[0][1])) < 0.05, q_paused - held[0][1]
    assert session.resume() is False                      # only a paused run resumes
    assert session.pause(200e9)[1] == [] and session.phase == 'holding'   # an ended run stays


def test_a_paused_jtc_session_holds_where_the_robot_is():
    from ilc_ros.core.external.session import HomingSettings, JtcSession
    from ilc_ros.core.models.robot import load_arm
    arm = load_arm(robot='planar3')
    ilc = ReferenceIlc(smooth_reference(dt=0.004, tf=0.4), [0.5] * 3,
                       joint_names=list(arm.joint_names))
    session = JtcSession(arm, ilc, 2, HomingSettings(timeout=5.0))
    q = np.array([0.1, 0.2, 0.3])
    session.on_state(0, q, np.zeros(3), now_ns=0)
    command, _ = session.tick(1_000_000)
    assert session.phase == 'homing' and len(command.times) > 1
    hold, events = session.pause(2_000_000)
    assert session.phase == 'paused' and events == []      # homing: no trial to end
    assert hold.stamp_ns == 2_000_000 and len(hold.times) == 1
    np.testing.assert_array_equal(hold.positions[0], q)
    np.testing.assert_array_equal(hold.velocities[0], 0.0)
    assert session.tick(3_000_000) == (None, [])            # nothing sent while paused
    assert session.resume() and session.tick(4_000_000)[0] is not None   # homing again
