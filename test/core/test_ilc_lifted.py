"""The lifted closed-loop model: against finite differences of the nonlinear simulation."""

import numpy as np
import pytest

from ilc_ros.core.errors import IlcDimensionError
from ilc_ros.core.ilc.lifted import (_rk4_step_jacobian, LtvModel, manipulator_closed_loop,
                                     nominal_torque)
from ilc_ros.core.joint_space.controller import JointGains, JointLearningController
from ilc_ros.core.models.manipulator import ManipulatorPlant
from ilc_ros.core.models.puma560 import build_model
from ilc_ros.systems.kuc1991.core.batch import run_trial
from ilc_ros.systems.kuc1991.core.trajectory import sample_reference

K = np.array([100.0, 200.0, 100.0])
L = np.array([30.0, 70.0, 30.0])


def random_ltv(rng, N=40, nx=4, nu=2):
    A = np.eye(nx) + 0.1 * rng.normal(size=(N, nx, nx))
    B = rng.normal(size=(N, nx, nu))
    return LtvModel(A, B, 0.01)


def test_simulate_adjoint_and_dense_agree():
    """G u by the sweep equals the dense G; the adjoint sweep is its transpose."""
    rng = np.random.default_rng(0)
    model = random_ltv(rng)
    G = model.dense()
    assert G.shape == (40 * 4, 40 * 2)
    u = rng.normal(size=(40, 2))
    x = model.simulate(u)
    np.testing.assert_array_equal(x[0], 0.0)
    np.testing.assert_allclose(G @ u.reshape(-1), x[1:].reshape(-1), rtol=1e-12, atol=1e-12)
    w = rng.normal(size=(41, 4))
    np.testing.assert_allclose(G.T @ w[1:].reshape(-1), model.adjoint(w).reshape(-1),
                               rtol=1e-12, atol=1e-12)
    # Strictly causal: the first input moves x_1 (through B_0) but no input moves x_0, and an
    # input at sample s leaves every state up to s untouched.
    assert np.all(G.reshape(40, 4, 40, 2)[np.triu_indices(40, 1)[0],
                                          :, np.triu_indices(40, 1)[1], :] == 0.0)
    np.testing.assert_array_equal(G[:4, :2], model.B[0])
    with pytest.raises(IlcDimensionError):
        model.simulate(np.zeros((39, 2)))


def test_rk4_step_jacobian_matches_finite_differences_of_the_plant():
    """The chained stage derivatives equal central differences of ManipulatorPlant.step."""
    model = build_model(5.0)
    rng = np.random.default_rng(1)
    dt = 0.005
    plant = ManipulatorPlant(model, [1e6] * 3, dt)
    for _ in range(3):
        q, v, tau = rng.uniform(-1, 1, 3), rng.uniform(-2, 2, 3), rng.uniform(-50, 50, 3)
        qn, vn, J = _rk4_step_jacobian(model, model.createData(), q, v, tau, dt)
        plant.reset(q, v)
        plant.step(tau)
        np.testing.assert_allclose(np.hstack((qn, vn)), np.hstack((plant.q, plant.dq)),
                                   rtol=0, atol=1e-14)
        x0 = np.hstack((q, v, tau))
        fd = np.zeros((6, 9))
        h = 1e-6
        for j in range(9):
            out = []
            for sign in (1, -1):
                x = x0.copy()
                x[j] += sign * h
                plant.reset(x[:3], x[3:6])
                plant.step(x[6:])
                out.append(np.hstack((plant.q, plant.dq)))
            fd[:, j] = (out[0] - out[1]) / (2 * h)
        np.testing.assert_allclose(J, fd, rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize('substeps', [1, 2])
def test_closed_loop_model_matches_the_nonlinear_trial(substeps):
    """A small change of the feedforward moves a whole trial as the lifted model predicts.

    Around the feedforward that drives the arm along the reference (the nominal torque), the
    difference of two nonlinear trials (PD + feedforward, RK4, as the controller and the plant
    run them) equals ``G dH`` up to second-order terms: relative 1e-4 for a 2e-3 N m change.
    """
    ref = sample_reference('kuc1991', 0.5, 0.005)
    model = build_model(0.0)
    tau = nominal_torque(model, ref.q, ref.dq, ref.ddq)
    lm = manipulator_closed_loop(model, ref.q, ref.dq, tau, ref.dt, K, L, substeps=substeps)
    assert (lm.n_steps, lm.n_states, lm.n_inputs) == (100, 6, 3)
    plant = ManipulatorPlant(model, [1e6] * 3, ref.dt, substeps)
    gains = JointGains.create(K, L, 0.6)

    def deviation(H):
        record = run_trial(plant, JointLearningController(ref, gains, H=H), learn=False)
        return -np.hstack((record.e, record.de))        # x - x_d

    H0 = np.vstack((tau, tau[-1:]))
    rng = np.random.default_rng(2)
    dH = np.zeros_like(H0)
    dH[:-1] = rng.normal(scale=1e-3, size=(100, 3))
    moved = deviation(H0 + dH) - deviation(H0)
    predicted = lm.simulate(dH[:-1])
    assert np.abs(predicted).max() > 1e-6
    np.testing.assert_allclose(moved, predicted, rtol=0, atol=1e-4 * np.abs(predicted).max())
    # A wrong sign of the feedback in the model is caught: without the PD term the model's
    # response differs from the trial's by far more than the tolerance.
    open_loop = manipulator_closed_loop(model, ref.q, ref.dq, tau, ref.dt, 0 * K, 0 * L,
                                        substeps=substeps)
    assert np.abs(open_loop.simulate(dH[:-1]) - moved).max() > 1e-2 * np.abs(moved).max()


def test_nominal_torque_drives_the_arm_along_the_reference():
    """The held nominal torque (RNEA averaged over the period) keeps the open-loop arm close.

    Over 0.5 s without feedback it drifts less than 2e-4 rad, against 2e-2 rad for the RNEA
    torque of the period's start: the averaging is what makes the linearisation point a
    trajectory of the sampled plant.
    """
    import pinocchio as pin
    ref = sample_reference('kuc1991', 0.5, 0.005)
    model = build_model(0.0)
    data = model.createData()
    average = nominal_torque(model, ref.q, ref.dq, ref.ddq)
    start = np.array([pin.rnea(model, data, q, v, a)
                      for q, v, a in zip(ref.q, ref.dq, ref.ddq)])[:-1]
    drift = []
    for tau in (average, start):
        plant = ManipulatorPlant(model, [1e6] * 3, ref.dt)
        plant.reset(ref.q[0], ref.dq[0])
        worst = 0.0
        for k in range(ref.n_samples - 1):
            plant.step(tau[k])
            worst = max(worst, np.abs(plant.q - ref.q[k + 1]).max())
        drift.append(worst)
    assert drift[0] < 2e-4 and drift[1] > 50 * drift[0]
