"""Tests of kuc1991.core.convergence against the hand-written Newton-Euler model."""

import numpy as np
from puma560_reference import ARMATURE, jacobian_model, newton_euler
import pytest

from ilc_ros.core.joint_space.controller import JointGains
from ilc_ros.core.joint_space.convergence import check_conditions, linearisation
from ilc_ros.core.models.puma560 import build_model
from ilc_ros.core.trajectory import Reference
from ilc_ros.systems.kuc1991.core.trajectory import sample_reference

PAPER = {'K': (100.0, 200.0, 100.0), 'L': (30.0, 70.0, 30.0), 'beta': 0.6}
SAMPLES = (0, 37, 150, 433, 800, 1111, 1200)


@pytest.fixture(scope='module')
def paper_ref():
    """Sample the paper's reference, 6 s at 5 ms."""
    return sample_reference()


def sub_reference(ref, idx):
    """Keep only the samples idx of a reference."""
    idx = list(idx)
    return Reference(ref.dt, ref.q[idx], ref.dq[idx], ref.ddq[idx])


def independent_linearisation(q, dq, ddq, payload, h=1e-6):
    """C_d, dC_d/dt, E_d, F_d of the numpy model by central differences."""
    F, E = np.zeros((3, 3)), np.zeros((3, 3))
    for c in range(3):
        e = np.zeros(3)
        e[c] = h
        F[:, c] = (newton_euler(q + e, dq, ddq, payload)
                   - newton_euler(q - e, dq, ddq, payload)) / (2 * h)
        E[:, c] = (newton_euler(q, dq + e, ddq, payload)
                   - newton_euler(q, dq - e, ddq, payload)) / (2 * h)
    C = jacobian_model(q, payload)[0] + np.diag(ARMATURE)
    # dD(q_d(t))/dt = sum_j dD/dq_j dq_j: a directional difference along dq.
    Cdot = (jacobian_model(q + h * dq, payload)[0]
            - jacobian_model(q - h * dq, payload)[0]) / (2 * h)
    return C, Cdot, E, F


# ----------------------------------------------------------------------------- linearisation


@pytest.mark.parametrize('payload', [0.0, 5.0])
def test_linearisation_matches_finite_differences(paper_ref, payload):
    """F_d = dtau/dq, E_d = dtau/d(dq), C_d = D, dC_d/dt = dD/dt at reference samples."""
    sub = sub_reference(paper_ref, SAMPLES)
    C, Cdot, E, F = linearisation(build_model(payload), sub)
    assert C.shape == Cdot.shape == E.shape == F.shape == (len(SAMPLES), 3, 3)
    for j in range(len(SAMPLES)):
        Ci, Cdi, Ei, Fi = independent_linearisation(sub.q[j], sub.dq[j], sub.ddq[j], payload)
        np.testing.assert_allclose(F[j], Fi, rtol=1e-5, atol=1e-5 * np.abs(Fi).max())
        # E_d = 0 where dq_d = 0 (samples 0, 150, ...): compare on the scale of the whole set.
        np.testing.assert_allclose(E[j], Ei, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(C[j], Ci, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(Cdot[j], Cdi, rtol=1e-5, atol=1e-7)
        np.testing.assert_array_equal(C[j], C[j].T)
        np.testing.assert_allclose(Cdot[j], Cdot[j].T, atol=1e-12)


def test_linearisation_is_not_trivially_zero(paper_ref):
    """At a moving sample, E_d, F_d and dC_d/dt are clearly non-zero (the checks can fail)."""
    C, Cdot, E, F = linearisation(build_model(0.0), sub_reference(paper_ref, [37, 38]))
    assert np.abs(E[0]).max() > 0.1 and np.abs(F[0]).max() > 1.0
    assert np.abs(Cdot[0]).max() > 0.1


# ----------------------------------------------------------------------------- report


def _norms_by_hand(ref, payload=0.0):
    mats = [independent_linearisation(ref.q[k], ref.dq[k], ref.ddq[k], payload)
            for k in range(ref.n_samples)]
    return [max(np.linalg.norm(m[i], 2) for m in mats) for i in range(4)]


def test_report_norms_match_independent_model(paper_ref):
    """||C_d||_m, ||dC_d/dt||_m, ||E_d||_m, ||F_d||_m over every 20th sample, by hand."""
    sub = sub_reference(paper_ref, range(0, paper_ref.n_samples, 20))
    report = check_conditions(build_model(0.0), sub, JointGains.create(**PAPER))
    c_max, cdot_max, e_max, f_max = _norms_by_hand(sub)
    assert report.C_max == pytest.approx(c_max, rel=1e-10)
    assert report.Cdot_max == pytest.approx(cdot_max, rel=1e-6)
    assert report.E_max == pytest.approx(e_max, rel=1e-6)
    assert report.F_max == pytest.approx(f_max, rel=1e-6)


def test_report_formulas_rederived(paper_ref):
    """lambda_min, l_a, l_b, lhs, rhs, holds and margins follow the Theorem's formulas."""
    for K, L, beta in [(PAPER['K'], PAPER['L'], 0.6), ((1000.0, 2000.0, 1000.0),
                                                       (300.0, 700.0, 300.0), 0.6),
                       ((500.0,) * 3, (100.0,) * 3, (0.6, 1.9, 0.6))]:
        g = JointGains.create(K, L, beta)
        r = check_conditions(build_model(0.0), paper_ref, g)
        lam = np.min((2.0 - np.asarray(g.beta)) * np.asarray(L))
        assert r.lambda_min == pytest.approx(lam, rel=1e-15)
        assert r.a == pytest.approx(min(np.asarray(K) / np.asarray(L)), rel=1e-15)
        assert r.l_a == pytest.approx(lam - (2 * r.a * r.C_max + r.Cdot_max), rel=1e-13)
        assert r.l_b == pytest.approx(lam - 2 / r.a * r.F_max, rel=1e-13)
        assert r.rhs == pytest.approx(r.F_max / r.a, rel=1e-15)
        if r.l_a > 0 and r.l_b > 0:
            assert r.lhs == pytest.approx(np.sqrt(r.l_a * r.l_b), rel=1e-15)
        else:
            assert np.isnan(r.lhs)
        assert r.holds == bool(r.l_a > 0 and r.l_b > 0 and r.lhs > r.rhs)
        assert r.margins[:2] == (r.l_a, r.l_b)
        d = r.as_dict()
        assert d['holds'] == r.holds and d['l_a'] == r.l_a and d['F_max'] == r.F_max


def test_per_joint_beta_takes_the_smallest_eigenvalue(paper_ref):
    """With beta (0.6, 1.9, 0.6), L 100: lambda_min((2 - beta) L) = 0.1 * 100 = 10."""
    r = check_conditions(build_model(0.0), paper_ref,
                         JointGains.create((500.0,) * 3, (100.0,) * 3, (0.6, 1.9, 0.6)))
    assert r.lambda_min == pytest.approx(10.0, rel=1e-14)


@pytest.mark.parametrize('a', [2.5, 1.0 / 3.0, 7.0])
def test_proportional_gains(paper_ref, a):
    """K = a L exactly (up to rounding): proportional True and a equals the ratio."""
    L = np.array([30.0, 70.0, 30.0])
    r = check_conditions(build_model(0.0), paper_ref, JointGains.create(a * L, L, 0.6))
    assert r.proportional is True
    assert r.a == pytest.approx(a, rel=1e-14)
    assert 'not a multiple' not in r.summary()


def test_paper_gains_not_proportional(paper_ref):
    """K (100, 200, 100), L (30, 70, 30): proportional False, a = min K/L = 200/70."""
    r = check_conditions(build_model(0.0), paper_ref, JointGains.create(**PAPER))
    assert r.proportional is False
    assert r.a == pytest.approx(200.0 / 70.0, rel=1e-15)
    assert 'not a multiple of L' in r.summary() and 'indicative' in r.summary()


def test_nearly_proportional_is_not_proportional(paper_ref):
    """A 1e-6 relative mismatch of one ratio is not 'proportional'."""
    L = np.array([30.0, 70.0, 30.0])
    K = 2.5 * L * np.array([1.0, 1.0 + 1e-6, 1.0])
    assert check_conditions(build_model(0.0), paper_ref, JointGains.create(K, L, 0.6)) \
        .proportional is False


def test_small_ratios_not_proportional(paper_ref):
    """K (1e-6, 5e-6, 1e-6), L 1000: ratios differ 5x, so proportional is False."""
    g = JointGains.create((1e-6, 5e-6, 1e-6), (1000.0,) * 3, 0.6)
    assert check_conditions(build_model(0.0), paper_ref, g).proportional is False


def test_holds_flips_with_larger_gains(paper_ref):
    """Paper gains: the conditions do not hold; K and L both 10x: they hold."""
    model = build_model(0.0)
    paper = check_conditions(model, paper_ref, JointGains.create(**PAPER))
    assert paper.holds is False
    assert 'do NOT hold' in paper.summary()
    big = check_conditions(model, paper_ref, JointGains.create(
        np.array(PAPER['K']) * 10, np.array(PAPER['L']) * 10, 0.6))
    assert big.holds is True
    assert all(m > 0 for m in big.margins)
    assert 'conditions hold' in big.summary()


def test_summary_never_prints_nan_when_the_third_condition_is_undefined(paper_ref):
    """Paper gains: l_b < 0, so sqrt(l_a l_b) is undefined; the line says why, not 'nan'."""
    paper = check_conditions(build_model(0.0), paper_ref, JointGains.create(**PAPER))
    assert paper.l_b < 0 and np.isnan(paper.lhs)
    text = paper.summary()
    assert 'nan' not in text.lower()
    failed = [n for n, v in (('l_a', paper.l_a), ('l_b', paper.l_b)) if v <= 0]
    assert f'not evaluated ({" and ".join(failed)} <= 0 already fails)' in text


def test_scaling_l_alone_never_satisfies_l_b(paper_ref):
    """K fixed, L x s: a = K/L shrinks as 1/s, so l_b = s (1.4 L - 2 F_max L/K) stays < 0."""
    model = build_model(0.0)
    for s in (1.0, 10.0, 100.0):
        r = check_conditions(model, paper_ref, JointGains.create(
            PAPER['K'], np.array(PAPER['L']) * s, 0.6))
        assert r.l_b < 0 and r.holds is False
        assert r.l_b == pytest.approx(s * (1.4 * 30.0 - 2 * r.F_max * 70.0 / 200.0), rel=1e-12)


def test_proportional_design_holds(paper_ref):
    """K = 5 L with L = 100 (unit-free check): l_a, l_b > 0 and the cross condition holds."""
    r = check_conditions(build_model(0.0), paper_ref,
                         JointGains.create((500.0,) * 3, (100.0,) * 3, 0.6))
    assert r.proportional and r.holds
    lam = 1.4 * 100.0
    assert r.l_a == pytest.approx(lam - 10.0 * r.C_max - r.Cdot_max, rel=1e-13)
