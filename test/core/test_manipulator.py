"""Tests of ilc_ros.core.models.manipulator, and the payload of core.models.puma560.build_model."""

import numpy as np
import pinocchio as pin
from puma560_reference import ARMATURE, forward_kinematics, jacobian_model, newton_euler
import pytest

from ilc_ros.core.errors import IlcDimensionError, IlcValueError
from ilc_ros.core.models.manipulator import (ManipulatorPlant, PayloadSchedule,
                                             SinusoidalDisturbance)
from ilc_ros.core.models.puma560 import build_model, GRAVITY, PUMA560_KUC, wrist_centre_in_frame3

LIMITS = np.array([97.6, 186.4, 89.4])


def make_plant(payload=0.0, dt=0.005, substeps=1, disturbance=None):
    """Build a PUMA plant with the paper's limits."""
    return ManipulatorPlant(build_model(payload), LIMITS, dt, substeps, disturbance)


def random_state(seed, vel=2.0):
    """Seeded (q, dq)."""
    rng = np.random.default_rng(seed)
    return rng.uniform(-np.pi, np.pi, 3), rng.uniform(-vel, vel, 3)


def one_period(plant, q0, dq0, tau):
    """Reset to (q0, dq0), hold tau one period; return the state (q, dq) stacked."""
    plant.reset(q0, dq0)
    plant.step(tau)
    return np.concatenate([plant.q, plant.dq])


# ----------------------------------------------------------------------------- limits


def test_limits_are_the_paper_values():
    """The model and parameter set carry 97.6, 186.4, 89.4 N m."""
    np.testing.assert_array_equal(PUMA560_KUC.torque_limits, LIMITS)
    np.testing.assert_array_equal(build_model(0.0).effortLimit, LIMITS)


@pytest.mark.parametrize('cmd, applied, mask', [
    ((1e6, -1e6, 0.0), (97.6, -186.4, 0.0), (True, True, False)),
    ((-1e6, 1e6, -1e6), (-97.6, 186.4, -89.4), (True, True, True)),
    ((97.6, -186.4, 89.4), (97.6, -186.4, 89.4), (False, False, False)),
    ((97.7, 0.0, -89.5), (97.6, 0.0, -89.4), (True, False, True)),
])
def test_step_clips_to_limits(cmd, applied, mask):
    """Whatever is commanded, the applied torque is within +-limit and the mask says which."""
    plant = make_plant()
    q0, dq0 = random_state(1)
    plant.reset(q0, dq0)
    out, sat = plant.step(np.array(cmd))
    np.testing.assert_array_equal(out, applied)
    np.testing.assert_array_equal(sat, mask)
    # The motion is the one of commanding the clipped torque.
    other = make_plant()
    np.testing.assert_array_equal(np.concatenate([plant.q, plant.dq]),
                                  one_period(other, q0, dq0, np.array(applied)))


def test_random_huge_commands_never_exceed_limits():
    """Seeded commands up to 1e9 N m: |applied| <= limit and saturated == (|cmd| > limit)."""
    rng = np.random.default_rng(2)
    plant = make_plant()
    plant.reset(*random_state(2, vel=0.5))
    for _ in range(50):
        cmd = rng.choice([-1.0, 1.0], 3) * 10.0 ** rng.uniform(0, 9, 3)
        out, sat = plant.step(cmd)
        assert np.all(np.abs(out) <= LIMITS)
        np.testing.assert_array_equal(sat, np.abs(cmd) > LIMITS)
        np.testing.assert_array_equal(out, np.where(sat, np.sign(cmd) * LIMITS, cmd))


@pytest.mark.parametrize('cmd, exc', [
    ((np.nan, 0.0, 0.0), IlcValueError), ((0.0, np.inf, 0.0), IlcValueError),
    ((0.0, 0.0, -np.inf), IlcValueError), ((0.0, 0.0), IlcDimensionError),
    ((0.0, 0.0, 0.0, 0.0), IlcDimensionError), (np.zeros((3, 1)), IlcDimensionError),
    (0.0, IlcDimensionError),
])
def test_bad_command_raises_and_leaves_state(cmd, exc):
    """Non-finite or wrong-shape commands raise; q, dq and t are untouched."""
    plant = make_plant()
    q0, dq0 = random_state(3)
    plant.reset(q0, dq0)
    plant.step(np.zeros(3))
    q, dq, t = plant.q.copy(), plant.dq.copy(), plant.t
    with pytest.raises(exc):
        plant.step(np.array(cmd))
    np.testing.assert_array_equal(plant.q, q)
    np.testing.assert_array_equal(plant.dq, dq)
    assert plant.t == t


@pytest.mark.parametrize('kwargs', [
    {'torque_limits': (97.6, 186.4)}, {'torque_limits': (97.6, 0.0, 89.4)},
    {'torque_limits': (97.6, -1.0, 89.4)}, {'torque_limits': (np.nan, 186.4, 89.4)},
    {'dt': 0.0}, {'dt': -0.005}, {'dt': np.nan}, {'substeps': 0}, {'substeps': 1.5},
])
def test_plant_rejects_bad_settings(kwargs):
    """Bad limits, dt or substeps are refused with IlcValueError."""
    args = {'model': build_model(0.0), 'torque_limits': LIMITS, 'dt': 0.005, 'substeps': 1}
    args.update(kwargs)
    with pytest.raises(IlcValueError):
        ManipulatorPlant(**args)


def test_reset_checks_shape_and_zeroes_clock():
    """A reset puts the clock at 0 and refuses a wrong-length state."""
    plant = make_plant()
    plant.reset(np.zeros(3), np.zeros(3))
    for _ in range(3):
        plant.step(np.zeros(3))
    assert plant.t == pytest.approx(0.015, abs=1e-15)
    plant.reset(np.ones(3), np.zeros(3))
    assert plant.t == 0.0
    with pytest.raises(IlcDimensionError):
        plant.reset(np.zeros(2), np.zeros(3))


# ----------------------------------------------------------------------------- integration


def _independent_rhs(x, tau, payload=0.0):
    """(dq, ddq) from the hand-written model: ddq = (M + armature)^-1 (tau - h(q, dq))."""
    q, dq = x[:3], x[3:]
    mass = jacobian_model(q, payload)[0] + np.diag(ARMATURE)
    bias = newton_euler(q, dq, np.zeros(3), payload)
    return np.concatenate([dq, np.linalg.solve(mass, tau - bias)])


@pytest.mark.parametrize('payload', [0.0, 5.0])
def test_step_is_classical_rk4_of_independent_model(payload):
    """One period (2 substeps) equals textbook RK4 on the numpy Newton-Euler model."""
    dt, substeps = 0.01, 2
    plant = make_plant(payload, dt, substeps)
    q0, dq0 = random_state(4)
    tau = np.array([20.0, -50.0, 10.0])
    got = one_period(plant, q0, dq0, tau)
    x, h = np.concatenate([q0, dq0]), dt / substeps
    for _ in range(substeps):
        k1 = _independent_rhs(x, tau, payload)
        k2 = _independent_rhs(x + 0.5 * h * k1, tau, payload)
        k3 = _independent_rhs(x + 0.5 * h * k2, tau, payload)
        k4 = _independent_rhs(x + h * k3, tau, payload)
        x = x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    np.testing.assert_allclose(got, x, rtol=1e-11, atol=1e-11)
    assert plant.t == pytest.approx(dt, abs=1e-15)


def _order_ratios(disturbance=None, seed=5, dt=0.02):
    q0, dq0 = random_state(seed)
    tau = np.array([5.0, 30.0, -8.0]) if disturbance is not None else np.zeros(3)
    fine = one_period(make_plant(dt=dt, substeps=64, disturbance=disturbance), q0, dq0, tau)
    errs = [np.linalg.norm(one_period(make_plant(dt=dt, substeps=s, disturbance=disturbance),
                                      q0, dq0, tau) - fine) for s in (1, 2, 4, 8)]
    return np.array(errs[:-1]) / np.array(errs[1:]), errs


@pytest.mark.parametrize('seed', [5, 6, 7])
def test_rk4_is_fourth_order_in_substeps(seed):
    """Zero torque, one 20 ms period: the error vs substeps=64 falls ~16x per doubling."""
    ratios, errs = _order_ratios(seed=seed)
    assert errs[0] > 1e-11, errs   # well above rounding
    assert np.all((ratios > 13.0) & (ratios < 19.5)), (ratios, errs)


def test_rk4_stays_fourth_order_with_time_varying_disturbance():
    """A 5-8 Hz disturbance sampled at t, t + h/2, t + h keeps order 4 (not 1)."""
    dist = SinusoidalDisturbance(amplitude=(30.0, 60.0, 20.0), frequency=(5.0, 8.0, 6.0),
                                 phase=(0.3, 1.0, -0.5), offset=(1.0, -2.0, 0.5))
    ratios, errs = _order_ratios(disturbance=dist, seed=8)
    assert errs[0] > 1e-11, errs
    assert np.all((ratios > 13.0) & (ratios < 19.5)), (ratios, errs)


# ----------------------------------------------------------------------------- disturbance


def test_constant_disturbance_equals_commanding_tau_minus_d():
    """T_a = d (constant): stepping tau equals stepping tau - d without disturbance."""
    d = np.array([7.5, -20.0, 3.25])
    dist = SinusoidalDisturbance(amplitude=(0.0,) * 3, frequency=(0.0,) * 3, phase=(0.0,) * 3,
                                 offset=tuple(d))
    assert not dist.is_zero
    rng = np.random.default_rng(9)
    disturbed, clean = make_plant(substeps=3, disturbance=dist), make_plant(substeps=3)
    q0, dq0 = random_state(9)
    disturbed.reset(q0, dq0)
    clean.reset(q0, dq0)
    for _ in range(40):
        tau = rng.uniform(-50.0, 50.0, 3)
        applied, sat = disturbed.step(tau)
        np.testing.assert_array_equal(applied, tau)   # the reported torque excludes T_a
        assert not sat.any()
        clean.step(tau - d)
    np.testing.assert_allclose(disturbed.q, clean.q, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(disturbed.dq, clean.dq, rtol=1e-13, atol=1e-13)


def test_disturbance_acts_after_saturation():
    """The limit clips the command; the disturbance is added on top, unclipped."""
    d = np.array([50.0, 0.0, 0.0])
    dist = SinusoidalDisturbance(amplitude=(0.0,) * 3, frequency=(0.0,) * 3, phase=(0.0,) * 3,
                                 offset=tuple(d))
    q0, dq0 = random_state(10)
    disturbed = make_plant(disturbance=dist)
    disturbed.reset(q0, dq0)
    applied, sat = disturbed.step(np.array([1e4, 0.0, 0.0]))
    np.testing.assert_array_equal(applied, [97.6, 0.0, 0.0])
    expected = one_period(make_plant(), q0, dq0, np.array([97.6 - 50.0, 0.0, 0.0]))
    np.testing.assert_allclose(np.concatenate([disturbed.q, disturbed.dq]), expected,
                               rtol=1e-13, atol=1e-13)


def test_disturbance_values_and_zero_detection():
    """T_a(t) = offset + amp sin(2 pi f t + phase); all-zero amplitude/offset is dropped."""
    dist = SinusoidalDisturbance(amplitude=(2.0, 0.0, 1.0), frequency=(0.5, 3.0, 0.25),
                                 phase=(0.0, 0.0, np.pi / 2), offset=(0.0, 1.0, -1.0))
    np.testing.assert_allclose(dist(0.5), [2.0, 1.0, -1.0 + np.cos(np.pi / 4)], atol=1e-15)
    zero = SinusoidalDisturbance(amplitude=(0.0,) * 3, frequency=(5.0,) * 3, phase=(1.0,) * 3,
                                 offset=(0.0,) * 3)
    assert zero.is_zero and make_plant(disturbance=zero).disturbance is None


def test_disturbance_repeats_every_trial():
    """The disturbance uses time since reset: two trials with equal commands are identical."""
    dist = SinusoidalDisturbance(amplitude=(10.0, 20.0, 5.0), frequency=(1.3, 0.7, 2.1),
                                 phase=(0.0, 0.4, 0.8), offset=(0.0,) * 3)
    plant = make_plant(disturbance=dist)
    q0, dq0 = random_state(11)
    runs = []
    for _ in range(2):
        plant.reset(q0, dq0)
        for _ in range(30):
            plant.step(np.array([1.0, 2.0, 3.0]))
        runs.append(np.concatenate([plant.q, plant.dq]))
    np.testing.assert_array_equal(runs[0], runs[1])


# ----------------------------------------------------------------------------- payload


def test_payload_schedule_mass_at():
    """5 kg from trial 51: none in 1..50, 5 kg from 51 on; first_trial 0 means never."""
    sched = PayloadSchedule(mass=5.0, first_trial=51)
    assert [sched.mass_at(t) for t in (1, 50, 51, 52, 80)] == [0.0, 0.0, 5.0, 5.0, 5.0]
    assert isinstance(sched.mass_at(60), float)
    never = PayloadSchedule(mass=5.0, first_trial=0)
    assert all(never.mass_at(t) == 0.0 for t in (0, 1, 51, 10 ** 6))
    assert PayloadSchedule().mass_at(100) == 0.0


@pytest.mark.parametrize('m_p', [0.5, 5.0, 12.0])
def test_payload_adds_mass_at_the_wrist_centre(m_p):
    """build_model(m_p): total mass +m_p, link 3 COM moves to the mass-weighted mean."""
    base, loaded = build_model(0.0), build_model(m_p)
    total = sum(inertia.mass for inertia in base.inertias)
    np.testing.assert_allclose(sum(inertia.mass for inertia in loaded.inertias), total + m_p,
                               rtol=1e-14)
    np.testing.assert_allclose(total, 17.40 + 4.80, rtol=1e-14)
    wrist = np.array([-0.0203, -0.4331, 0.0])
    np.testing.assert_allclose(wrist_centre_in_frame3(), wrist, atol=1e-15)
    c3 = np.array([0.0, -0.070, 0.014])
    np.testing.assert_allclose(loaded.inertias[3].lever, (4.80 * c3 + m_p * wrist) / (4.80 + m_p),
                               atol=1e-14)
    for j in (1, 2):
        assert loaded.inertias[j].mass == base.inertias[j].mass


@pytest.mark.parametrize('m_p', [0.5, 5.0])
def test_payload_gravity_torque_is_m_p_g_lever_arm(m_p):
    """G(q; m_p) - G(q; 0) = m_p g d z_wrist / dq, z_wrist from hand-written kinematics."""
    base, loaded = build_model(0.0), build_model(m_p)
    d0, d1 = base.createData(), loaded.createData()
    rng = np.random.default_rng(12)
    for q in [np.zeros(3)] + [rng.uniform(-np.pi, np.pi, 3) for _ in range(8)]:
        diff = (pin.computeGeneralizedGravity(loaded, d1, q)
                - pin.computeGeneralizedGravity(base, d0, q))
        frames = forward_kinematics(q)
        wrist = frames[3][:3, 3]
        # Lever arm of joint j: (z_j x (p_wrist - o_j)) . z0 (vertical velocity per rad/s).
        lever = np.array([np.cross(frames[j][:3, 2], wrist - frames[j][:3, 3])[2]
                          for j in range(3)])
        np.testing.assert_allclose(diff, m_p * GRAVITY * lever, rtol=1e-10, atol=1e-10)
    # q = 0 by hand: the wrist is 0.4318 - 0.0203 m out from joint 2, 0.0203 m behind joint 3.
    q = np.zeros(3)
    diff = (pin.computeGeneralizedGravity(loaded, d1, q)
            - pin.computeGeneralizedGravity(base, d0, q))
    np.testing.assert_allclose(diff, m_p * GRAVITY * np.array([0.0, -(0.4318 - 0.0203), 0.0203]),
                               atol=1e-12)


@pytest.mark.parametrize('m_p', [-1.0, -1e-9, float('nan'), float('inf')])
def test_build_model_rejects_bad_payload(m_p):
    """A negative or non-finite payload is refused with a message naming payload_mass."""
    with pytest.raises(ValueError, match='payload_mass'):
        build_model(m_p)


def test_set_model_swaps_the_payload():
    """After set_model(build_model(5)) the plant sags more than without the payload."""
    plant = make_plant()
    q0 = np.array([0.0, -np.pi / 4, np.pi / 2])
    light = one_period(plant, q0, np.zeros(3), np.zeros(3))
    plant.set_model(build_model(5.0))
    heavy = one_period(plant, q0, np.zeros(3), np.zeros(3))
    expected = one_period(make_plant(5.0), q0, np.zeros(3), np.zeros(3))
    np.testing.assert_array_equal(heavy, expected)
    assert not np.allclose(light, heavy, rtol=0, atol=1e-9)


@pytest.mark.parametrize('substeps', [1, 3])
@pytest.mark.parametrize('unrolled', [True, False])
def test_step_values_on_floats_is_step_bit_for_bit(substeps, unrolled):
    # The plant node's path (a tuple of floats off the wire): the same states, applied torques
    # and saturation, with commands inside and beyond the limits; the same errors. Both float
    # forms: the 3 joints written out, and the one for any number of joints.
    limits = [97.6, 186.4, 89.4]
    a = ManipulatorPlant(build_model(2.0), limits, 0.005, substeps)
    b = ManipulatorPlant(build_model(2.0), limits, 0.005, substeps)
    b.FLOATS_UNROLLED = unrolled
    for p in (a, b):
        p.reset([0.1, -0.4, 0.3], [0.2, 0.0, -0.1])
    rng = np.random.default_rng(substeps)
    for _ in range(300):
        tau = rng.normal(size=3) * 120.0
        applied, saturated = a.step(tau)
        got, any_saturated = b.step_values(tuple(tau.tolist()))
        assert np.array(got).tobytes() == applied.tobytes()
        assert any_saturated == bool(saturated.any())
        assert (a.q.tobytes(), a.dq.tobytes(), a.t) == (b.q.tobytes(), b.dq.tobytes(), b.t)
        assert np.array(b.state_values()).tobytes() == np.array([a.q, a.dq]).tobytes()
    with pytest.raises(IlcValueError, match='NaN or Inf'):
        b.step_values((float('nan'), 0.0, 0.0))
    with pytest.raises(IlcDimensionError):
        b.step_values((0.0, 0.0))
    assert b.step_values(np.zeros(3))[1] is False            # an ndarray: step()'s path
