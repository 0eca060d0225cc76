"""Check the Pinocchio PUMA 560 model (joints 1-3) against a hand-written numpy model.

Nothing here calls Pinocchio to build the reference: the kinematics, the recursive Newton-Euler
equations (Craig's modified-DH form) and the Jacobian/energy form of the Lagrangian are written
from the physical description (modified DH table, link inertias, armature, point payload at the
wrist centre), and Pinocchio's rnea/crba/aba/gravity/frames are compared with them.
"""

import numpy as np
import pinocchio as pin
from puma560_reference import (ARMATURE, forward_kinematics, G0, gravity_fd, jacobian_model,
                               link_kinetic_energy, newton_euler, potential, random_states,
                               TOL)
import pytest

from ilc_ros.core.models.puma560 import build_model


def pin_mass(model, data, q):
    """Symmetrised CRBA mass matrix."""
    m = pin.crba(model, data, q)
    return np.triu(m) + np.triu(m, 1).T


@pytest.fixture(params=[0.0, 5.0], ids=['no_payload', 'payload_5kg'])
def payload(request):
    """Payload mass (kg) at the wrist centre."""
    return request.param


@pytest.fixture
def model_data(payload):
    """Pinocchio model and a fresh data object for the payload."""
    model = build_model(payload)
    return model, model.createData()


def test_independent_methods_agree(payload):
    """Newton-Euler and Jacobian M/G of the reference agree with each other (self-check)."""
    for q, dq, ddq in random_states(1):
        mass, _ = jacobian_model(q, payload)
        g = gravity_fd(q, payload)
        np.testing.assert_allclose(newton_euler(q, 0 * dq, 0 * ddq, payload), g,
                                   rtol=1e-7, atol=1e-7)
        for k in range(3):
            e = np.zeros(3)
            e[k] = 1.0
            col = newton_euler(q, 0 * dq, e, payload) - newton_euler(q, 0 * dq, 0 * e, payload)
            np.testing.assert_allclose(col, mass[:, k] + ARMATURE * e, **TOL)
        np.testing.assert_allclose(link_kinetic_energy(q, dq, payload),
                                   0.5 * dq @ (mass + np.diag(ARMATURE)) @ dq, **TOL)
        # Power balance: dq . (C dq) = 0.5 dq^T Mdot dq, with Mdot by central differences.
        h = 1e-6
        m_dot = (jacobian_model(q + h * dq, payload)[0]
                 - jacobian_model(q - h * dq, payload)[0]) / (2 * h)
        c_dq = newton_euler(q, dq, 0 * ddq, payload) - newton_euler(q, 0 * dq, 0 * ddq, payload)
        np.testing.assert_allclose(dq @ c_dq, 0.5 * dq @ m_dot @ dq, rtol=1e-6, atol=1e-6)


def test_rnea_matches_newton_euler(model_data, payload):
    """pin.rnea (armature*ddq included) equals the hand-written Newton-Euler torques."""
    model, data = model_data
    for q, dq, ddq in random_states(2):
        np.testing.assert_allclose(pin.rnea(model, data, q, dq, ddq),
                                   newton_euler(q, dq, ddq, payload), **TOL)


def test_crba_matches_jacobian_mass(model_data, payload):
    """pin.crba equals sum(m Jv^T Jv + Jw^T R I R^T Jw) + diag(armature)."""
    model, data = model_data
    for q, _, _ in random_states(3):
        np.testing.assert_allclose(pin_mass(model, data, q),
                                   jacobian_model(q, payload)[0] + np.diag(ARMATURE), **TOL)


def test_gravity_and_nonlinear_effects(model_data, payload):
    """Compare gravity and nonlinear effects with the hand-written model.

    computeGeneralizedGravity equals grad(PE) and nonLinearEffects equals NE at ddq = 0.
    """
    model, data = model_data
    for q, dq, ddq in random_states(4):
        np.testing.assert_allclose(pin.computeGeneralizedGravity(model, data, q),
                                   gravity_fd(q, payload), rtol=1e-7, atol=1e-7)
        np.testing.assert_allclose(pin.nonLinearEffects(model, data, q, dq),
                                   newton_euler(q, dq, 0 * ddq, payload), **TOL)


def test_aba_matches_forward_dynamics(model_data, payload):
    """pin.aba equals solve(M, tau - h) with the reference M and h."""
    model, data = model_data
    rng = np.random.default_rng(5)
    for q, dq, _ in random_states(6):
        tau = rng.uniform(-80.0, 80.0, 3)
        mass = jacobian_model(q, payload)[0] + np.diag(ARMATURE)
        bias = newton_euler(q, dq, np.zeros(3), payload)
        np.testing.assert_allclose(pin.aba(model, data, q, dq, tau),
                                   np.linalg.solve(mass, tau - bias), **TOL)


def test_wrist_centre_frame(model_data):
    """The 'wrist_centre' frame placement equals the reference frame-4 transform."""
    model, data = model_data
    if not model.existFrame('wrist_centre'):
        pytest.skip('model has no wrist_centre frame')
    fid = model.getFrameId('wrist_centre')
    for q, _, _ in random_states(7):
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        np.testing.assert_allclose(data.oMf[fid].homogeneous, forward_kinematics(q)[3], **TOL)


def test_gravity_at_zero_configuration(model_data, payload):
    """At q = 0: G = (0, -g (m2 x2 + m3 a2 + mp (a2 + a3)), -g mp a3); joint 1 carries none."""
    model, data = model_data
    q = np.zeros(3)
    # COM x-coordinates in the base at q = 0: link 2 at 0.068, link 3 at 0.4318 (its COM lies
    # on the joint-3 axis in x), payload at 0.4318 - 0.0203; joint 3 sits at x = 0.4318.
    expected = np.array([
        0.0,
        -G0 * (17.40 * 0.068 + 4.80 * 0.4318 + payload * (0.4318 - 0.0203)),
        G0 * payload * 0.0203,
    ])
    g_pin = pin.computeGeneralizedGravity(model, data, q)
    np.testing.assert_allclose(gravity_fd(q, payload), expected, rtol=1e-7, atol=1e-7)
    np.testing.assert_allclose(g_pin, expected, rtol=1e-9, atol=1e-9)
    assert abs(g_pin[0]) < 1e-12


def test_free_motion_conserves_energy(model_data, payload):
    """RK4 on pin.aba (tau = 0, dt = 1e-4, 0.5 s) keeps KE + PE constant to 1e-6 relative."""
    model, data = model_data
    q, dq, _ = next(random_states(8, count=1, vel=1.5))
    x, dt, zero = np.concatenate([q, dq]), 1e-4, np.zeros(3)

    def rhs(state):
        return np.concatenate([state[3:], pin.aba(model, data, state[:3], state[3:], zero)])

    def energy(state):
        return (link_kinetic_energy(state[:3], state[3:], payload)
                + potential(state[:3], payload))

    e0 = energy(x)
    scale = link_kinetic_energy(q, dq, payload) + abs(potential(q, payload))
    for _ in range(5000):
        k1 = rhs(x)
        k2 = rhs(x + 0.5 * dt * k1)
        k3 = rhs(x + 0.5 * dt * k2)
        k4 = rhs(x + dt * k3)
        x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert abs(energy(x) - e0) <= 1e-6 * scale, (energy(x), e0, scale)
