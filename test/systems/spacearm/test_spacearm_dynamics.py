"""The controllers' model against the plant: second formulations, closed forms, structure.

The reduced model (base translation eliminated by linear momentum, wheels as momentum + modified
base, Euler-angle attitude, pairwise parameters) is checked against the free-flyer plant model
with the wheels as joints: Pinocchio's RNEA and CRBA on it, and a simulation of the plant itself.
"""

import numpy as np
import pinocchio as pin
import pytest
from scipy.integrate import solve_ivp

from ilc_ros.core.joint_space.controller import JointGains
from ilc_ros.systems.spacearm.core.controllers import default_ilc_gains
from ilc_ros.systems.spacearm.core.convergence import angular_momentum, check_ilc_conditions
from ilc_ros.systems.spacearm.core.model import (
    build_pinned_model, build_plant_model, euler_from_rotation, euler_rate_matrix,
    quaternion_xyzw, rotation_from_euler, SpaceArmParams)
from ilc_ros.systems.spacearm.core.plant import SpaceArmPlant
from ilc_ros.systems.spacearm.core.reduced import parameters_of, SpaceArmControlModel
from ilc_ros.systems.spacearm.core.trajectory import sample_reference


def _euler_rate_matrix_dot(euler, rates):
    """dE/dt written out independently of the package (Z-Y-X angles)."""
    _, th, ph = euler
    _, dth, dph = rates
    d_th = np.array([[-np.cos(th), 0, 0], [-np.sin(ph) * np.sin(th), 0, 0],
                     [-np.cos(ph) * np.sin(th), 0, 0]])
    d_ph = np.array([[0, 0, 0], [np.cos(ph) * np.cos(th), -np.sin(ph), 0],
                     [-np.sin(ph) * np.cos(th), -np.cos(ph), 0]])
    return dth * d_th + dph * d_ph


def _plant_motion(params, y, dy, ddy, wheel_rate, wheel_acc, rng):
    """Full free-flyer (q, v, a) realising (y, dy, ddy) with zero linear momentum and no force."""
    model = build_plant_model(params)
    data = model.createData()
    E = euler_rate_matrix(y[:3])
    omega = E @ dy[:3]
    domega = E @ ddy[:3] + _euler_rate_matrix_dot(y[:3], dy[:3]) @ dy[:3]
    q = np.concatenate((rng.normal(size=3), quaternion_xyzw(rotation_from_euler(y[:3])), y[3:],
                        rng.uniform(-3, 3, 3)))
    v = np.concatenate((np.zeros(3), omega, dy[3:], wheel_rate))
    cmap = pin.computeCentroidalMap(model, data, q)
    v[:3] = np.linalg.solve(cmap[:3, :3], -cmap[:3, 3:] @ v[3:])
    a = np.concatenate((np.zeros(3), domega, ddy[3:], wheel_acc))
    a[:3] = -pin.rnea(model, data, q, v, a)[:3] / params.total_mass()
    return model, data, q, v, a, omega, domega


@pytest.mark.parametrize('n_links', [3, 7])
def test_controller_model_equals_plant_rnea(n_links):
    """Modified base + wheel momentum + pairwise terms == RNEA with the wheels as joints (1e-9)."""
    params = SpaceArmParams.default(n_links)
    cm = SpaceArmControlModel(params)
    theta = parameters_of(params, cm.layout)
    A, Ja = params.wheel_axes, params.wheel_spin_inertias
    rng = np.random.default_rng(n_links)
    for _ in range(10):
        y = rng.uniform(-1.2, 1.2, cm.ny)
        dy, ddy = rng.normal(size=cm.ny), rng.normal(size=cm.ny)
        wheel_rate, wheel_acc = 50.0 * rng.normal(size=3), 5.0 * rng.normal(size=3)
        model, data, q, v, a, omega, domega = _plant_motion(params, y, dy, ddy, wheel_rate,
                                                            wheel_acc, rng)
        tau = pin.rnea(model, data, q, v, a).copy()
        n = n_links
        assert np.abs(pin.computeCentroidalMomentum(model, data, q, v).linear).max() < 1e-10
        assert np.abs(tau[:3]).max() < 1e-9               # no force on the base
        h = A @ (Ja * (A.T @ omega + wheel_rate))         # wheel momentum, base frame
        pdot = Ja * (A.T @ domega + wheel_acc)            # d/dt of the spin momenta
        model_tau = cm.inverse_dynamics(y, dy, ddy, h, theta)
        E = euler_rate_matrix(y[:3])
        # attitude rows: model + wheel reaction = generalized force of the base torque
        np.testing.assert_allclose(model_tau[:3] + E.T @ A @ pdot, E.T @ tau[3:6], rtol=0,
                                   atol=1e-9)
        np.testing.assert_allclose(model_tau[3:], tau[6:6 + n], rtol=0, atol=1e-9)
        np.testing.assert_allclose(pdot, tau[6 + n:], rtol=0, atol=1e-9)   # wheel equation


def test_measured_base_model_equals_plant_rnea():
    """The O(n) option (prismatic base, measured) reproduces RNEA with any base motion."""
    params = SpaceArmParams.default(3)
    cm = SpaceArmControlModel(params, 'measured_base')
    theta = parameters_of(params, cm.layout)
    model = build_plant_model(params)
    data = model.createData()
    A, Ja = params.wheel_axes, params.wheel_spin_inertias
    rng = np.random.default_rng(11)
    for _ in range(10):
        x, dx, ddx = rng.uniform(-1, 1, cm.nx), rng.normal(size=cm.nx), rng.normal(size=cm.nx)
        wheel_rate, wheel_acc = 40.0 * rng.normal(size=3), 3.0 * rng.normal(size=3)
        rot = rotation_from_euler(x[3:6])
        E = euler_rate_matrix(x[3:6])
        omega = E @ dx[3:6]
        domega = E @ ddx[3:6] + _euler_rate_matrix_dot(x[3:6], dx[3:6]) @ dx[3:6]
        v_body = rot.T @ dx[:3]
        a_body = rot.T @ ddx[:3] - np.cross(omega, v_body)   # d/dt of body components
        q = np.concatenate((x[:3], quaternion_xyzw(rot), x[6:], np.zeros(3)))
        v = np.concatenate((v_body, omega, dx[6:], wheel_rate))
        a = np.concatenate((a_body, domega, ddx[6:], wheel_acc))
        tau = pin.rnea(model, data, q, v, a)
        h = A @ (Ja * (A.T @ omega + wheel_rate))
        pdot = Ja * (A.T @ domega + wheel_acc)
        model_tau = cm.inverse_dynamics(x, dx, ddx, h, theta)
        np.testing.assert_allclose(model_tau[:3], rot @ tau[:3], rtol=0, atol=1e-9)
        np.testing.assert_allclose(model_tau[3:6] + E.T @ A @ pdot, E.T @ tau[3:6], rtol=0,
                                   atol=1e-9)
        np.testing.assert_allclose(model_tau[6:], tau[6:9], rtol=0, atol=1e-9)


@pytest.mark.parametrize('formulation', ['reduced', 'measured_base'])
def test_recursive_form_equals_explicit_regressor(formulation):
    """Y theta and Y^T s computed recursively equal the explicit regressor's, and Y is linear."""
    params = SpaceArmParams.default(4)
    cm = SpaceArmControlModel(params, formulation)
    theta = parameters_of(params, cm.layout)
    rng = np.random.default_rng(5)
    for _ in range(5):
        x, dx, dx_r, ddx_r, s = (rng.normal(size=cm.nx) for _ in range(5))
        h = rng.normal(size=3) * 10
        Y = cm.regressor(x, dx, dx_r, ddx_r)
        tau, grad = cm.torque_and_gradient(x, dx, dx_r, ddx_r, h, theta, s)
        gyro = cm.gyroscopic(x, dx_r, h)
        np.testing.assert_allclose(Y @ theta + gyro, tau, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(Y.T @ s, grad, rtol=1e-12, atol=1e-10)
        other = rng.normal(size=theta.size)
        np.testing.assert_allclose(cm.torque(x, dx, dx_r, ddx_r, h, other) - gyro, Y @ other,
                                   rtol=1e-10, atol=1e-8)


def test_polarized_regressor_is_the_christoffel_form():
    """The pinned model's polarized RNEA regressor: EL at dx_r = dx, symmetric, skew dM - 2C.

    Y(x, v, v_r, a_r) theta = M a_r + C(x, v) v_r with C from the Christoffel symbols, checked
    by three properties: it reduces to RNEA when v_r = v, C(x, v) w = C(x, w) v, and
    dM/dt - 2C (with the gyroscopic G added) is skew.
    """
    params = SpaceArmParams.default(3)
    cm = SpaceArmControlModel(params)
    theta = parameters_of(params, cm.layout)
    pinned = build_pinned_model(params)
    rng = np.random.default_rng(2)
    std_only = theta.copy()
    std_only[cm.layout.n_std:] = 0.0
    zero = np.zeros(cm.nx)
    for _ in range(5):
        x, v, w, a = (rng.normal(size=cm.nx) for _ in range(4))
        h = 20.0 * rng.normal(size=3)
        np.testing.assert_allclose(cm.torque(x, v, v, a, np.zeros(3), std_only),
                                   pin.rnea(pinned, pinned.createData(), x, v, a), atol=1e-9)
        cvw = cm.torque(x, v, w, zero, np.zeros(3), theta)
        cwv = cm.torque(x, w, v, zero, np.zeros(3), theta)
        np.testing.assert_allclose(cvw, cwv, rtol=1e-12, atol=1e-10)
        C = np.column_stack([cm.torque(x, v, e, zero, h, theta) for e in np.eye(cm.nx)])
        eps = 1e-6
        Mdot = (cm.mass_matrix(x + eps * v, theta) - cm.mass_matrix(x - eps * v, theta)) / (
            2 * eps)
        N = Mdot - 2.0 * C
        assert np.abs(N + N.T).max() < 1e-6 * np.abs(Mdot).max()
        assert np.abs(N).max() > 1e-3          # not trivially zero


def test_reduced_inertia_is_the_schur_complement_of_the_plant_inertia():
    """M(y) = T^T (M_rr - M_rl M_ll^-1 M_lr, wheels' spin removed) T from the plant's CRBA."""
    params = SpaceArmParams.default(3)
    cm = SpaceArmControlModel(params)
    theta = parameters_of(params, cm.layout)
    model = build_plant_model(params)
    data = model.createData()
    A, Ja = params.wheel_axes, params.wheel_spin_inertias
    rng = np.random.default_rng(4)
    for _ in range(5):
        y = rng.uniform(-1.2, 1.2, cm.ny)
        q = np.concatenate((rng.normal(size=3), quaternion_xyzw(rotation_from_euler(y[:3])),
                            y[3:], np.zeros(3)))
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        ll, rr = slice(0, 3), slice(3, 12)
        schur = M[rr, rr] - M[rr, ll] @ np.linalg.solve(M[ll, ll], M[ll, rr])
        # eliminate the wheel rates at fixed spin momentum (Routh): Schur complement again
        ww, oq = slice(6, 9), slice(0, 6)
        routh = schur[oq, oq] - schur[oq, ww] @ np.linalg.solve(schur[ww, ww], schur[ww, oq])
        np.testing.assert_allclose(schur[ww, ww], np.diag(Ja), atol=1e-12)
        np.testing.assert_allclose(schur[0:3, ww], A * Ja, atol=1e-12)
        T = np.eye(6)
        T[:3, :3] = euler_rate_matrix(y[:3])
        np.testing.assert_allclose(cm.mass_matrix(y, theta), T.T @ routh @ T, atol=1e-9)


def test_reduced_model_simulation_equals_the_free_flyer_plant():
    """Integrating the reduced model gives the plant's attitude, arm and wheel rates."""
    params = SpaceArmParams.default(3)
    cm = SpaceArmControlModel(params)
    theta = parameters_of(params, cm.layout)
    A, Ja = params.wheel_axes, params.wheel_spin_inertias
    rng = np.random.default_rng(9)
    block, n_blocks = 0.05, 16
    torques = rng.uniform(-0.6, 0.6, (n_blocks, 6)) * params.torque_limits
    y0 = np.array([0.0, 0.0, 0.0, 0.2, 0.5, -1.0])
    plant = SpaceArmPlant(params, 0.005, substeps=2)
    plant.reset(y0[3:], wheel_dq=[15.0, -10.0, 25.0])
    zero = np.zeros(cm.ny)

    def rhs(_, state, tau):
        y, dy, p = state[:6], state[6:12], state[12:]
        h = A @ p
        generalized = np.concatenate((cm.attitude_force(y, tau[3:]), tau[:3]))
        bias = cm.torque(y, dy, dy, zero, h, theta)
        ddy = np.linalg.solve(cm.mass_matrix(y, theta), generalized - bias)
        return np.concatenate((dy, ddy, tau[3:]))

    p0 = Ja * np.array([15.0, -10.0, 25.0])
    state = np.concatenate((y0, np.zeros(6), p0))
    for tau in torques:
        state = solve_ivp(rhs, (0.0, block), state, method='DOP853', rtol=1e-11, atol=1e-12,
                          args=(tau,)).y[:, -1]
        for _ in range(int(round(block / plant.dt))):
            plant.step(tau)
    euler = euler_from_rotation(plant.base_rotation)
    omega = plant.v[3:6]
    wheel_rates = state[12:] / Ja - A.T @ omega
    assert np.abs(state[:3]).max() > 1e-3           # the base did rotate
    np.testing.assert_allclose(state[:3], euler, rtol=0, atol=1e-9)
    np.testing.assert_allclose(state[3:6], plant.q[7:10], rtol=0, atol=1e-9)
    np.testing.assert_allclose(state[9:12], plant.v[6:9], rtol=0, atol=1e-8)
    np.testing.assert_allclose(wheel_rates, plant.v[9:12], rtol=0, atol=1e-8)


def test_euler_rate_matrix_matches_the_pinned_model():
    """E(euler) d(euler)/dt is the base body's angular velocity in the pinned model."""
    params = SpaceArmParams.default(3)
    pinned = build_pinned_model(params)
    data = pinned.createData()
    rng = np.random.default_rng(1)
    for _ in range(5):
        x, v = rng.normal(size=pinned.nv), rng.normal(size=pinned.nv)
        pin.forwardKinematics(pinned, data, x, v)
        np.testing.assert_allclose(data.v[3].angular, euler_rate_matrix(x[:3]) @ v[:3],
                                   atol=1e-12)
        np.testing.assert_allclose(data.oMi[3].rotation, rotation_from_euler(x[:3]), atol=1e-12)
        np.testing.assert_allclose(euler_from_rotation(rotation_from_euler(x[:3] * 0.5)),
                                   x[:3] * 0.5, atol=1e-12)


def test_parameter_count_grows_as_n_squared():
    """The lifted vector has 10 (n + 1) + 16 (n + 1)^2 entries (measured_base: 10 (n + 1))."""
    for n in (1, 3, 12):
        params = SpaceArmParams.default(n)
        assert SpaceArmControlModel(params).layout.size == 10 * (n + 1) + 16 * (n + 1) ** 2
        assert SpaceArmControlModel(params, 'measured_base').layout.size == 10 * (n + 1)


def test_angular_momentum_of_the_reduced_model_is_the_plants():
    """L_b = E^-T M[att, :] dy + h equals the plant's centroidal angular momentum, base frame."""
    params = SpaceArmParams.default(3)
    cm = SpaceArmControlModel(params)
    theta = parameters_of(params, cm.layout)
    plant = SpaceArmPlant(params, 0.005)
    plant.reset([0.2, 0.5, -1.0], [0.3, -0.2, 0.5], base_v=[0.01, 0.02, 0.0, 0.05, -0.02, 0.03],
                wheel_dq=[10.0, -20.0, 30.0])
    for k in range(60):
        plant.step(np.array([5.0, -3.0, 2.0, 1.0, -1.0, 2.0]) * np.cos(0.1 * k))
        y, dy, h, rot = cm.coordinates(*plant.measurement())
        np.testing.assert_allclose(angular_momentum(cm, y, dy, h, theta),
                                   rot.T @ plant.momentum()[3:], rtol=0, atol=1e-9)
    assert np.linalg.norm(plant.momentum()[3:]) > 10.0


def test_kuc_conditions_fail_for_the_puma_gains_and_hold_for_large_uniform_ones():
    """Kuc's sufficient conditions on this plant: the PUMA pattern fails, L = K = 1200 holds."""
    params = SpaceArmParams.default(3)
    cm = SpaceArmControlModel(params)
    theta = parameters_of(params, cm.layout)
    ref = sample_reference(3, t_f=8.0, dt=0.005)
    puma = check_ilc_conditions(cm, theta, ref, default_ilc_gains(3), stride=400)
    assert not puma.holds and puma.l_a < -1000
    assert puma.C_max > 500          # kg m^2: the largest inertia of the reduced model
    strong = check_ilc_conditions(cm, theta, ref, JointGains.create(1200.0, 1200.0, 0.6, n=6),
                                  stride=400)
    assert strong.holds
