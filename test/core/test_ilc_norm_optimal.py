"""Norm-optimal ILC: the Riccati solution against the dense solve and the theory's guarantees."""

from dataclasses import dataclass

import numpy as np
import pytest

from ilc_ros.core.errors import IlcDimensionError, IlcValueError
from ilc_ros.core.ilc.laws import NormOptimalLaw
from ilc_ros.core.ilc.lifted import LtvModel, manipulator_closed_loop, nominal_torque
from ilc_ros.core.ilc.norm_optimal import dense_solve, NormOptimalSolver
from ilc_ros.core.models.puma560 import build_model
from ilc_ros.systems.kuc1991.core.trajectory import sample_reference


def random_ltv(rng, N=60, nx=4, nu=2, spread=0.05):
    A = np.eye(nx) + spread * rng.normal(size=(N, nx, nx))
    B = 0.2 * rng.normal(size=(N, nx, nu))
    return LtvModel(A, B, 0.01)


def test_scalar_one_step_closed_form():
    """N = 1, x_1 = b u: du = b q e / (b^2 q + r)."""
    b, q, r, e1 = 0.7, 3.0, 0.5, 2.0
    model = LtvModel(np.array([[[1.0]]]), np.array([[[b]]]), 1.0)
    du, e_next = NormOptimalSolver(model, [q], [r]).solve(np.array([[0.0], [e1]]))
    want = b * q * e1 / (b * b * q + r)
    assert du[0, 0] == pytest.approx(want, rel=1e-14)
    assert e_next[1, 0] == pytest.approx(e1 - b * want, rel=1e-14)


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_riccati_equals_the_dense_solve_on_a_random_ltv(seed):
    """The O(N) sweep gives the lifted argmin (G^T Q G + R)^{-1} G^T Q e to 1e-9."""
    rng = np.random.default_rng(seed)
    model = random_ltv(rng)
    Q = rng.uniform(0.1, 3.0, 4)
    R = rng.uniform(0.01, 1.0, 2)
    e = rng.normal(size=(61, 4))
    du, e_next = NormOptimalSolver(model, Q, R).solve(e)
    want = dense_solve(model.dense(), Q, R, e)
    np.testing.assert_allclose(du, want, rtol=0, atol=1e-9 * np.abs(want).max())
    np.testing.assert_allclose(e_next, e - model.simulate(du), rtol=0, atol=1e-12)


def test_riccati_equals_the_dense_solve_on_the_puma_closed_loop():
    """The same on a 0.3 s trial of the PUMA 560 loop, with the default weights (K^2, L^2, R)."""
    ref = sample_reference('kuc1991', 0.3, 0.005)
    model = build_model(0.0)
    lm = manipulator_closed_loop(model, ref.q, ref.dq,
                                 nominal_torque(model, ref.q, ref.dq, ref.ddq), ref.dt,
                                 [100.0, 200.0, 100.0], [30.0, 70.0, 30.0])
    Q = np.array([1e4, 4e4, 1e4, 900.0, 4900.0, 900.0])
    R = np.full(3, 0.01)
    e = np.random.default_rng(3).normal(scale=1e-2, size=(61, 6))
    du, _ = NormOptimalSolver(lm, Q, R).solve(e)
    want = dense_solve(lm.dense(), Q, R, e)
    np.testing.assert_allclose(du, want, rtol=0, atol=1e-9 * np.abs(want).max())


def test_the_cost_decreases_monotonically_on_an_exact_linear_plant():
    """Theory: ||e_{i+1}||_Q^2 + ||du||_R^2 <= ||e_i||_Q^2 when the model is the plant.

    The plant is an LTV system with a fixed initial-condition response y0 (what the error is
    with u = 0); the reference is reachable, so the error tends to zero.
    """
    rng = np.random.default_rng(4)
    plant = random_ltv(rng, N=50)
    Q, R = np.ones(4), np.full(2, 0.05)
    solver = NormOptimalSolver(plant, Q, R)
    target = plant.simulate(rng.normal(size=(50, 2)))      # reachable desired state
    u = np.zeros((50, 2))
    costs = []
    for _ in range(15):
        e = target - plant.simulate(u)
        du, e_pred = solver.solve(e)
        e_next = target - plant.simulate(u + du)
        np.testing.assert_allclose(e_next, e_pred, rtol=0, atol=1e-9 * np.abs(e).max())
        assert solver.cost(e_next, du) <= solver.cost(e) * (1 + 1e-12)
        costs.append(solver.cost(e))
        u = u + du
    assert all(b < a for a, b in zip(costs, costs[1:]))
    assert costs[-1] < 1e-3 * costs[0]


def test_a_smaller_r_learns_faster():
    """The trade-off: the first step removes more of the error when R is smaller."""
    rng = np.random.default_rng(5)
    plant = random_ltv(rng, N=50)
    e = plant.simulate(rng.normal(size=(50, 2)))
    left = [NormOptimalSolver(plant, np.ones(4), np.full(2, r)).solve(e)[1] for r in
            (1.0, 0.1, 0.01)]
    norms = [np.linalg.norm(x) for x in left]
    assert norms[0] > norms[1] > norms[2]


@dataclass
class Record:
    e: np.ndarray
    de: np.ndarray


def test_law_updates_the_applied_samples_and_keeps_the_last():
    """H(N) is never applied: the law leaves it; H(0..N-1) moves by the solver's du."""
    rng = np.random.default_rng(6)
    model = random_ltv(rng, N=30, nx=4, nu=2)
    solver = NormOptimalSolver(model, np.ones(4), np.full(2, 0.1))
    law = NormOptimalLaw(solver)
    H = rng.normal(size=(31, 2))
    rec = Record(e=rng.normal(size=(31, 2)), de=rng.normal(size=(31, 2)))
    out = law.update(H, rec)
    du, _ = solver.solve(np.hstack((rec.e, rec.de)))
    np.testing.assert_array_equal(out[-1], H[-1])
    np.testing.assert_allclose(out[:-1], H[:-1] + du, rtol=0, atol=1e-15)
    assert law.last['predicted_cost'] < law.last['cost']
    with pytest.raises(IlcDimensionError):
        law.update(H[:-1], rec)


def test_weights_are_checked():
    """R must be positive definite, Q positive semi-definite, both of the right size."""
    model = random_ltv(np.random.default_rng(7), N=5)
    with pytest.raises(IlcValueError, match='R must be positive definite'):
        NormOptimalSolver(model, np.ones(4), [1.0, 0.0])
    with pytest.raises(IlcValueError, match='Q must be positive semi-definite'):
        NormOptimalSolver(model, [1.0, -1.0, 1.0, 1.0], [1.0, 1.0])
    with pytest.raises(IlcDimensionError):
        NormOptimalSolver(model, np.ones(3), [1.0, 1.0])
    solver = NormOptimalSolver(model, np.ones(4), np.ones(2))
    with pytest.raises(IlcValueError, match='NaN'):
        solver.solve(np.full((6, 4), np.nan))
