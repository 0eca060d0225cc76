"""The zero-phase Q-filter, the Q-filtered PD-type law and its monotone-convergence check."""

from dataclasses import dataclass

import numpy as np
import pytest

from ilc_ros.core.errors import IlcConfigError
from ilc_ros.core.ilc.filters import shift_rows, ZeroPhaseLowpass
from ilc_ros.core.ilc.lifted import LtvModel
from ilc_ros.core.ilc.q_filter import check_pd_q, frequency_bound, lifted_norm, PdQLaw

DT = 0.005


def test_zero_phase_and_magnitude_squared():
    """A sinusoid passes without lag, scaled by |B|^2; at the cutoff the gain is 1/2 (-6 dB)."""
    t = np.arange(4000) * DT
    for f_hz, cutoff in ((1.0, 10.0), (10.0, 10.0), (25.0, 10.0)):
        q = ZeroPhaseLowpass(cutoff, DT, order=2)
        x = np.sin(2 * np.pi * f_hz * t)
        y = q(x)
        mid = slice(1000, 3000)
        gain = q.gain([2 * np.pi * f_hz * DT])[0]
        np.testing.assert_allclose(y[mid], gain * x[mid], rtol=0, atol=1e-6)
    assert ZeroPhaseLowpass(10.0, DT).gain([2 * np.pi * 10.0 * DT])[0] == pytest.approx(0.5)


def test_filter_arguments_are_checked():
    """Cutoff above Nyquist, a bad order or padding are refused with the reason."""
    with pytest.raises(IlcConfigError, match='Nyquist'):
        ZeroPhaseLowpass(100.0, DT)
    with pytest.raises(IlcConfigError, match='order'):
        ZeroPhaseLowpass(10.0, DT, order=9)
    with pytest.raises(IlcConfigError, match='padtype'):
        ZeroPhaseLowpass(10.0, DT, padtype='gust')
    with pytest.raises(IlcConfigError, match='kind'):
        ZeroPhaseLowpass(10.0, DT, kind='bessel')
    with pytest.raises(IlcConfigError, match='order 1'):
        ZeroPhaseLowpass(10.0, DT, order=2, kind='exponential')


def _exponential_forward_backward(x, cutoff, dt):
    """Run the recursion as written: y(k) = y(k-1) + alpha (x(k) - y(k-1)), then backwards."""
    alpha = 1.0 - np.exp(-2.0 * np.pi * cutoff * dt)
    y = np.array(x, dtype=float)
    for k in range(1, len(y)):
        y[k] = y[k - 1] + alpha * (y[k] - y[k - 1])
    for k in range(len(y) - 2, -1, -1):
        y[k] = y[k + 1] + alpha * (y[k] - y[k + 1])
    return y


@pytest.mark.parametrize('shape, cutoff, dt', [((251, 6), 5.0, 0.02), ((40,), 1.0, 0.02),
                                               ((3, 2), 20.0, 0.02), ((600, 3), 10.0, DT)])
def test_exponential_kind_is_the_first_order_smoother_both_ways(shape, cutoff, dt):
    """kind='exponential', no padding: the recursion forward then backward, to rounding."""
    x = np.random.default_rng(1).normal(size=shape).cumsum(axis=0)
    q = ZeroPhaseLowpass(cutoff, dt, order=1, padtype=None, kind='exponential')
    want = _exponential_forward_backward(x, cutoff, dt)
    np.testing.assert_allclose(q(x), want, rtol=0, atol=1e-13 * np.abs(want).max())
    c = np.full((50, 2), 3.25)                       # a constant passes unchanged
    np.testing.assert_allclose(q(c), c, rtol=1e-14)


def test_edge_handling_decides_the_filter_norm():
    """The lifted filter exceeds gain 1 at the trial's edges; far less with even padding."""
    even = np.linalg.norm(ZeroPhaseLowpass(10.0, DT, 2, 'even').matrix(600), 2)
    odd = np.linalg.norm(ZeroPhaseLowpass(10.0, DT, 2, 'odd').matrix(600), 2)
    assert 1.0 < even < 1.01 < 1.4 < odd


@dataclass
class Record:
    e: np.ndarray
    de: np.ndarray


def test_law_is_the_filtered_pd_update():
    """u_{i+1}(k) = Q[u_i + kp e(k+1) + kd de(k+1)] over k = 0..N-1, u(N) = u(N-1)."""
    rng = np.random.default_rng(0)
    q = ZeroPhaseLowpass(8.0, DT)
    law = PdQLaw([1.0, 2.0], [0.5, 0.1], 1, q)
    H = rng.normal(size=(201, 2))
    rec = Record(rng.normal(size=(201, 2)), rng.normal(size=(201, 2)))
    out = law.update(H, rec)
    want = q(H[:-1] + np.array([1.0, 2.0]) * rec.e[1:] + np.array([0.5, 0.1]) * rec.de[1:])
    np.testing.assert_allclose(out[:-1], want, rtol=0, atol=1e-14)
    np.testing.assert_array_equal(out[-1], out[-2])
    np.testing.assert_array_equal(shift_rows(rec.e, 2)[-3:], rec.e[[-1, -1, -1]])


def test_shift_rows_leads_by_shift_and_repeats_the_last_row():
    """Row k is a[min(k + shift, N)], for any shift (also past the end) and trailing shape."""
    a = np.arange(5 * 2 * 3, dtype=float).reshape(5, 2, 3)
    assert shift_rows(a, 0) is a
    for shift in (1, 2, 4, 5, 9):
        want = a[np.minimum(np.arange(5) + shift, 4)]
        np.testing.assert_array_equal(shift_rows(a, shift), want)


def mass_damper(N=120, m=1.5, c=30.0, k=100.0):
    """Return a sampled mass-spring-damper (state q, dq; input force), Euler, LTI.

    Like one PUMA joint under the paper's PD feedback: inertia 1.5 kg m^2, L = 30, K = 100.
    """
    A = np.array([[1.0, DT], [-k / m * DT, 1.0 - c / m * DT]])
    B = np.array([[0.0], [DT / m]])
    return LtvModel(np.repeat(A[None], N, 0), np.repeat(B[None], N, 0), DT)


def explicit_operator(model, kp, kd, shift, q):
    """Build the lifted matrix Q (I - Gamma S G) densely (the reference for the check)."""
    N, n = model.n_steps, model.n_inputs
    G = model.dense().reshape(N, model.n_states, N, n)
    G = np.concatenate((np.zeros((1,) + G.shape[1:]), G))           # dx_0 = 0
    rows = np.minimum(np.arange(N) + shift, N)
    gamma = np.hstack((np.diag(kp), np.diag(kd)))
    GS = np.einsum('ij,kjsl->kisl', gamma, G[rows]).reshape(N * n, N * n)
    Qm = np.kron(q.matrix(N), np.eye(n))
    return Qm @ (np.eye(N * n) - GS)


@pytest.mark.parametrize('kp, kd, cutoff', [(60.0, 18.0, 10.0), (1000.0, 1000.0, 40.0)])
def test_lifted_norm_equals_the_dense_singular_value(kp, kd, cutoff):
    """ARPACK on the sweeps gives the largest singular value of the explicit matrix."""
    model = mass_damper()
    q = ZeroPhaseLowpass(cutoff, DT)
    got = lifted_norm(model, [kp], [kd], 1, q)
    want = np.linalg.norm(explicit_operator(model, [kp], [kd], 1, q), 2)
    assert got == pytest.approx(want, rel=1e-8)


def test_frequency_bound_of_an_lti_loop():
    """On an LTI model the frozen-time bound is |Q(w)| |1 - z Gamma P(z)|, maximised over w."""
    model = mass_damper()
    q = ZeroPhaseLowpass(10.0, DT)
    bound, w_worst, _, _ = frequency_bound(model, [60.0], [18.0], 1, q, n_freq=2000)
    w = np.linspace(1e-3, np.pi, 2000)
    z = np.exp(1j * w)
    A, B = model.A[0], model.B[0]
    P = np.array([np.linalg.solve(zz * np.eye(2) - A, B)[:, 0] for zz in z])
    want = np.abs(q.gain(w) * (1 - z * (P @ np.array([60.0, 18.0]))))
    assert bound == pytest.approx(want.max(), rel=1e-10)
    assert w_worst == pytest.approx(w[np.argmax(want)])


def test_a_holding_check_means_monotone_convergence_on_the_linear_loop():
    """With ||T|| < 1 the feedforward approaches its fixed point monotonically; with > 1, not.

    The plant is the linear model itself, with a fixed free response (the error with u = 0).
    When the condition fails, a start along T's top singular vector moves away at once.
    """
    model = mass_damper()
    rng = np.random.default_rng(1)
    free = model.simulate(rng.normal(size=(120, 1)) * 5)           # x with u = 0 (a disturbance)

    def run(law, H, n):
        history = [H[:-1, 0].copy()]
        for _ in range(n):
            x = free + model.simulate(H[:-1])
            H = law.update(H, Record(-x[:, :1], -x[:, 1:]))
            history.append(H[:-1, 0].copy())
        return history

    verdicts = []
    for kp, kd, cutoff in ((60.0, 18.0, 10.0), (1000.0, 1000.0, 40.0)):
        q = ZeroPhaseLowpass(cutoff, DT)
        law = PdQLaw([kp], [kd], 1, q)
        report = check_pd_q(model, [kp], [kd], 1, q)
        T = explicit_operator(model, [kp], [kd], 1, q)
        first = run(law, np.zeros((121, 1)), 1)
        fixed = np.linalg.solve(np.eye(120) - T, first[1] - T @ first[0])
        assert report.lifted_norm == pytest.approx(np.linalg.norm(T, 2), rel=1e-8)
        verdicts.append(report.holds)
        if report.holds:
            history = run(law, np.zeros((121, 1)), 40)
            dist = [np.linalg.norm(h - fixed) for h in history]
            assert all(b <= a * report.lifted_norm * (1 + 1e-9) for a, b in zip(dist, dist[1:]))
            assert dist[-1] < 0.2 * dist[0]
        else:
            v = np.linalg.svd(T)[2][0]
            start = np.vstack(((fixed + v)[:, None], [[0.0]]))
            history = run(law, start, 1)
            dist = [np.linalg.norm(h - fixed) for h in history]
            assert dist[1] == pytest.approx(report.lifted_norm * dist[0], rel=1e-6)
            assert dist[1] > dist[0]
    assert verdicts == [True, False]
    assert 'condition holds' in check_pd_q(model, [60.0], [18.0], 1,
                                           ZeroPhaseLowpass(10.0, DT)).summary()
