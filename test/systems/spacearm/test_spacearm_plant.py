"""The free-floating plant: conservation laws, integrator order, limits, bad input, outputs."""

import numpy as np
import pinocchio as pin
import pytest

from ilc_ros.core.errors import IlcDimensionError, IlcValueError
from ilc_ros.systems.spacearm.core.model import build_plant_model, SpaceArmParams
from ilc_ros.systems.spacearm.core.plant import SpaceArmPlant

PARAMS = SpaceArmParams.default(3)
BLOCK = 0.04        # s: the torque is held over blocks of this length, whatever dt is


def _tumbling(dt, substeps=1, params=PARAMS):
    """Return a plant with the base tumbling and translating, the arm and wheels moving."""
    plant = SpaceArmPlant(params, dt, substeps)
    n = params.n_links
    plant.reset(np.linspace(0.2, -0.8, n), np.linspace(0.3, -0.4, n),
                base_v=[0.02, -0.01, 0.03, 0.05, -0.04, 0.06], wheel_dq=[20.0, -30.0, 10.0])
    return plant


def _momentum_drift(dt, horizon=2.0, params=PARAMS, scale=1.0):
    plant = _tumbling(dt, params=params)
    h0 = plant.momentum()
    rng = np.random.default_rng(7)
    per_block = int(round(BLOCK / dt))
    for _ in range(int(round(horizon / BLOCK))):
        tau = scale * rng.uniform(-1.0, 1.0, params.n_links + 3) * plant.torque_limits
        for _ in range(per_block):
            plant.step(tau)
    return plant.momentum() - h0, np.abs(h0).max()


def test_momentum_conserved_and_drift_falls_16x_when_dt_halves():
    """Linear and angular momentum drift only by RK4 error: order 4, about 16x per halving."""
    drifts = {dt: _momentum_drift(dt)[0] for dt in (0.02, 0.01, 0.005)}
    for part in (slice(0, 3), slice(3, 6)):
        coarse, mid, fine = (np.linalg.norm(drifts[dt][part]) for dt in (0.02, 0.01, 0.005))
        assert 12.0 < coarse / mid < 20.0, (coarse, mid)
        assert 12.0 < mid / fine < 20.0, (mid, fine)
    assert np.linalg.norm(drifts[0.005]) < 1e-5     # N s, N m s; torques up to 60 N m


def test_momentum_conserved_for_a_long_arm():
    """The conservation holds for n = 12 as well (the arm's structure does not matter)."""
    params = SpaceArmParams.default(12)
    drift, scale = _momentum_drift(0.005, horizon=0.4, params=params, scale=0.02)
    assert np.abs(drift).max() < 1e-6 * max(scale, 1.0)


def test_kinetic_energy_conserved_without_torque():
    """No torque, no external wrench: the kinetic energy is constant (another conservation)."""
    plant = _tumbling(0.005)
    energy = plant.kinetic_energy()
    for _ in range(400):
        plant.step(np.zeros(6))
    assert abs(plant.kinetic_energy() - energy) < 1e-9 * energy


def test_zero_momentum_start_keeps_the_centre_of_mass_fixed():
    """From rest the centre of mass does not move, whatever the joints do."""
    plant = SpaceArmPlant(PARAMS, 0.005)
    plant.reset([0.0, 0.5, -1.0])
    model, data = plant.model, plant.data
    c0 = pin.centerOfMass(model, data, plant.q).copy()
    rng = np.random.default_rng(3)
    for _ in range(400):
        plant.step(rng.uniform(-1, 1, 6) * plant.torque_limits)
    assert np.abs(pin.centerOfMass(model, data, plant.q) - c0).max() < 1e-9
    assert np.abs(plant.q[:3]).max() > 1e-3     # ...while the base itself does move


def test_torque_limits_always_enforced():
    """Whatever is commanded, at most the limits are applied, and the clipping is flagged."""
    plant = SpaceArmPlant(PARAMS, 0.005)
    plant.reset([0.0, 0.5, -1.0])
    cmd = np.array([1e6, -1e6, 30.0, 1e3, -5.0, -1e9])
    applied, saturated, _ = plant.step(cmd)
    np.testing.assert_array_equal(applied, [60.0, -60.0, 30.0, 10.0, -5.0, -10.0])
    np.testing.assert_array_equal(saturated, [True, True, False, True, False, True])
    np.testing.assert_array_equal(plant.joint_state()['effort'], applied)


def test_wheel_speed_limit_blocks_only_speeding_up():
    """A wheel at its speed limit gets no torque that would spin it faster; slowing is allowed."""
    plant = SpaceArmPlant(PARAMS, 0.005)
    plant.reset([0.0, 0.5, -1.0], wheel_dq=[600.0, -600.0, 100.0])
    applied, _, limited = plant.step(np.array([0.0, 0.0, 0.0, 5.0, 5.0, 5.0]))
    np.testing.assert_array_equal(limited, [True, False, False])
    np.testing.assert_array_equal(applied[3:], [0.0, 5.0, 5.0])


@pytest.mark.parametrize('cmd', [np.full(6, np.nan), np.array([0, 0, np.inf, 0, 0, 0.0]),
                                 np.zeros(5), np.zeros(9)])
def test_bad_commands_rejected(cmd):
    """NaN/Inf or a wrong length is refused and the state does not move."""
    plant = SpaceArmPlant(PARAMS, 0.005)
    plant.reset([0.0, 0.5, -1.0])
    q, v = plant.q.copy(), plant.v.copy()
    with pytest.raises((IlcValueError, IlcDimensionError)):
        plant.step(cmd)
    np.testing.assert_array_equal(plant.q, q)
    np.testing.assert_array_equal(plant.v, v)


def test_bad_reset_and_settings_rejected():
    """Bad initial states and settings name the offending value."""
    plant = SpaceArmPlant(PARAMS, 0.005)
    with pytest.raises(IlcDimensionError, match='arm_q must have 3'):
        plant.reset([0.0, 0.5])
    with pytest.raises(IlcValueError, match='unit length'):
        plant.reset([0.0, 0.5, -1.0], base_q=[0, 0, 0, 0, 0, 0, 2.0])
    with pytest.raises(IlcValueError, match='NaN'):
        plant.reset([0.0, np.nan, -1.0])
    with pytest.raises(IlcValueError, match='dt must be'):
        SpaceArmPlant(PARAMS, 0.0)
    with pytest.raises(IlcValueError, match='substeps'):
        SpaceArmPlant(PARAMS, 0.005, substeps=0)


def test_outputs_match_the_state():
    """joint_states, IMU and odometry carry the state in the documented layout and frames."""
    plant = _tumbling(0.005)
    for _ in range(20):
        plant.step(np.array([1.0, -2.0, 0.5, 0.3, -0.2, 0.1]))
    js, imu, odom = plant.joint_state(), plant.imu(), plant.odometry()
    assert js['name'] == ('arm_joint1', 'arm_joint2', 'arm_joint3', 'wheel_x', 'wheel_y',
                          'wheel_z')
    model = build_plant_model(PARAMS)
    for i, name in enumerate(js['name']):
        jid = model.getJointId(name)
        assert js['position'][i] == plant.q[model.joints[jid].idx_q]
        assert js['velocity'][i] == plant.v[model.joints[jid].idx_v]
    np.testing.assert_array_equal(imu['orientation'], odom['orientation'])
    np.testing.assert_array_equal(imu['angular_velocity'], plant.v[3:6])
    # the odometry twist is in the base frame: rotated to the world it is dp/dt of the base
    before = plant.q[:3].copy()
    v_world = plant.base_linear_velocity_world()
    plant.step(np.zeros(6))
    np.testing.assert_allclose((plant.q[:3] - before) / plant.dt, v_world, atol=2e-4)
    q_meas, dq_meas = plant.measurement()
    js = plant.joint_state()
    np.testing.assert_array_equal(q_meas[:6], js['position'])
    np.testing.assert_array_equal(q_meas[6:], plant.imu()['orientation'])
    np.testing.assert_array_equal(dq_meas[:6], plant.joint_state()['velocity'])
    np.testing.assert_array_equal(dq_meas[6:], plant.imu()['angular_velocity'])
    assert abs(np.linalg.norm(q_meas[6:]) - 1.0) < 1e-12
