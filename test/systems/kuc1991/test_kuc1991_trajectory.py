"""Tests of ilc_ros.core.trajectory: the Kuc trajectory, sampling and Reference."""

import dataclasses

import numpy as np
import pytest

from ilc_ros.core.errors import IlcDimensionError, IlcValueError
from ilc_ros.core.trajectory import Reference
from ilc_ros.systems.kuc1991.core.trajectory import kuc_trajectory, sample_reference, TRAJECTORIES


def test_kuc_trajectory_values_at_zero():
    """At t = 0: q = (pi/3, -pi/3 - pi/4, pi/2), dq = 0, ddq = -w^2 amp with w = 4 pi / 3."""
    q, dq, ddq = kuc_trajectory([0.0])
    np.testing.assert_allclose(q[0], [np.pi / 3, -np.pi / 3 - np.pi / 4, np.pi / 2], rtol=1e-15)
    np.testing.assert_array_equal(dq[0], [0.0, 0.0, 0.0])
    w2 = (4.0 * np.pi / 3.0) ** 2
    np.testing.assert_allclose(ddq[0], -w2 * np.array([np.pi / 3, -np.pi / 3, np.pi / 2]),
                               rtol=1e-14)


def test_kuc_trajectory_hand_values_at_quarter_period():
    """At t = 0.375 s (a quarter period): q = offset, dq = -w amp."""
    q, dq, ddq = kuc_trajectory([0.375])
    w = 4.0 * np.pi / 3.0
    np.testing.assert_allclose(q[0], [0.0, -np.pi / 4, 0.0], atol=1e-15)
    np.testing.assert_allclose(dq[0], -w * np.array([np.pi / 3, -np.pi / 3, np.pi / 2]),
                               rtol=1e-14)
    np.testing.assert_allclose(ddq[0], 0.0, atol=1e-14)


def test_kuc_trajectory_shapes_and_period():
    """Shape (n, 3) for any input shape; period 1.5 s (4 periods in 6 s)."""
    rng = np.random.default_rng(0)
    t = rng.uniform(0.0, 4.5, 50)
    a, b = kuc_trajectory(t), kuc_trajectory(t + 1.5)
    for x, y in zip(a, b):
        assert x.shape == (50, 3)
        np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-12)
    assert kuc_trajectory(0.25)[0].shape == (1, 3)
    assert kuc_trajectory(np.zeros((2, 2)))[0].shape == (4, 3)
    # Half a period is not a period (the test above can fail).
    assert not np.allclose(kuc_trajectory(t)[0], kuc_trajectory(t + 0.75)[0])


def test_kuc_trajectory_derivatives_consistent():
    """Central differences of q give dq, of dq give ddq (rtol 1e-6)."""
    rng = np.random.default_rng(1)
    t = rng.uniform(0.0, 6.0, 40)
    h = 1e-5
    q, dq, ddq = kuc_trajectory(t)
    qp, dqp, _ = kuc_trajectory(t + h)
    qm, dqm, _ = kuc_trajectory(t - h)
    scale_dq = np.abs(dq).max()
    scale_ddq = np.abs(ddq).max()
    np.testing.assert_allclose((qp - qm) / (2 * h), dq, rtol=1e-6, atol=1e-6 * scale_dq)
    np.testing.assert_allclose((dqp - dqm) / (2 * h), ddq, rtol=1e-6, atol=1e-6 * scale_ddq)


def test_sample_reference_paper_grid():
    """6 s at 5 ms: 1201 samples, t_k = k dt, values equal kuc_trajectory."""
    ref = sample_reference('kuc1991', 6.0, 0.005)
    assert ref.n_samples == 1201 and ref.n_joints == 3
    assert ref.dt == 0.005
    assert ref.t_f == pytest.approx(6.0, abs=1e-12)
    np.testing.assert_allclose(ref.times, np.arange(1201) * 0.005, rtol=0, atol=0)
    q, dq, ddq = kuc_trajectory(ref.times)
    np.testing.assert_array_equal(ref.q, q)
    np.testing.assert_array_equal(ref.dq, dq)
    np.testing.assert_array_equal(ref.ddq, ddq)
    # The trajectory comes back to its start after 4 periods.
    np.testing.assert_allclose(ref.q[-1], ref.q[0], atol=1e-12)
    assert sample_reference().n_samples == 1201   # the defaults are the paper's


@pytest.mark.parametrize('t_f, dt, n', [(1.0, 0.1, 11), (0.3, 0.1, 4), (0.005, 0.005, 2),
                                        (6.0, 0.001, 6001)])
def test_sample_reference_counts(t_f, dt, n):
    """round(t_f / dt) + 1 samples, also for t_f/dt not exact in binary floating point."""
    assert sample_reference('kuc1991', t_f, dt).n_samples == n


@pytest.mark.parametrize('dt', [0.0, -0.005, float('nan'), float('inf')])
def test_sample_reference_rejects_bad_dt(dt):
    """A dt <= 0 or non-finite is refused naming dt."""
    with pytest.raises(IlcValueError, match='dt'):
        sample_reference('kuc1991', 6.0, dt)


@pytest.mark.parametrize('t_f, dt', [(6.0012, 0.005), (1.0, 0.3), (6.0, 0.007), (0.001, 0.005),
                                     (float('nan'), 0.005), (0.0, 0.005)])
def test_sample_reference_rejects_t_f_not_multiple_of_dt(t_f, dt):
    """t_f not a whole number of samples (or < dt, or NaN) is refused naming t_f."""
    with pytest.raises(IlcValueError, match='t_f'):
        sample_reference('kuc1991', t_f, dt)


def test_sample_reference_rejects_unknown_trajectory():
    """An unknown name is refused, naming it and listing the known ones."""
    assert 'kuc1991' in TRAJECTORIES
    with pytest.raises(IlcValueError, match="'figure8'.*kuc1991"):
        sample_reference('figure8', 6.0, 0.005)


# ----------------------------------------------------------------------------- Reference


def _arrays(n=4, j=3, seed=2):
    rng = np.random.default_rng(seed)
    return [rng.normal(size=(n, j)) for _ in range(3)]


@pytest.mark.parametrize('which', [0, 1, 2])
@pytest.mark.parametrize('bad', [np.nan, np.inf])
def test_reference_rejects_non_finite(which, bad):
    """A NaN or Inf in q, dq or ddq is refused, naming the array."""
    arrays = _arrays()
    arrays[which][1, 2] = bad
    with pytest.raises(IlcValueError, match=('q', 'dq', 'ddq')[which]):
        Reference(0.005, *arrays)


@pytest.mark.parametrize('shapes', [((4, 3), (4, 3), (4, 2)), ((4, 3), (5, 3), (4, 3)),
                                    ((4,), (4,), (4,)), ((1, 3), (1, 3), (1, 3)),
                                    ((2, 4, 3), (2, 4, 3), (2, 4, 3))])
def test_reference_rejects_bad_shapes(shapes):
    """Mismatched shapes, 1-D arrays or fewer than 2 samples are refused."""
    arrays = [np.zeros(s) for s in shapes]
    with pytest.raises(IlcDimensionError):
        Reference(0.005, *arrays)


@pytest.mark.parametrize('dt', [0.0, -1.0, float('nan')])
def test_reference_rejects_bad_dt(dt):
    """A Reference needs a finite dt > 0."""
    with pytest.raises(IlcValueError, match='dt'):
        Reference(dt, *_arrays())


def test_reference_is_read_only_and_copies_inputs():
    """Arrays cannot be written, fields cannot be rebound, the caller's arrays stay writable."""
    arrays = _arrays()
    ref = Reference(0.005, *arrays)
    for name in ('q', 'dq', 'ddq'):
        with pytest.raises(ValueError):
            getattr(ref, name)[0, 0] = 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        ref.dt = 0.01
    before = ref.q.copy()
    arrays[0][0, 0] += 1.0   # the caller's array is still writable, and not shared
    np.testing.assert_array_equal(ref.q, before)


def test_reference_fingerprint():
    """Same data: same fingerprint; other dt or q: another one."""
    q, dq, ddq = _arrays()
    base = Reference(0.005, q, dq, ddq).fingerprint()
    assert isinstance(base, str) and len(base) == 16
    assert Reference(0.005, q.copy(), dq.copy(), ddq.copy()).fingerprint() == base
    assert Reference(0.01, q, dq, ddq).fingerprint() != base
    q2 = q.copy()
    q2[2, 1] += 1e-6
    assert Reference(0.005, q2, dq, ddq).fingerprint() != base
    dq2 = dq.copy()
    dq2[0, 0] -= 1e-3
    assert Reference(0.005, q, dq2, ddq).fingerprint() != base
    paper = sample_reference()
    assert paper.fingerprint() == sample_reference().fingerprint()
    assert sample_reference(t_f=3.0).fingerprint() != paper.fingerprint()
    assert sample_reference(dt=0.01).fingerprint() != paper.fingerprint()
