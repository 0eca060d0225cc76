"""Tests of the joint-space controller (core/joint_space: gains, update law, metrics)."""

import numpy as np
import pytest

from ilc_ros.core.errors import IlcConfigError, IlcDimensionError, IlcError, IlcValueError
from ilc_ros.core.joint_space.controller import JointGains, JointLearningController, kuc_update
from ilc_ros.core.joint_space.metrics import METRIC_NAMES, record_metrics, trial_metrics
from ilc_ros.core.trajectory import Reference

K0, L0, BETA0 = (100.0, 200.0, 100.0), (30.0, 70.0, 30.0), 0.6


def small_reference(n_samples=5, n_joints=3, dt=0.005, seed=0):
    """Build a short Reference with seeded random samples."""
    rng = np.random.default_rng(seed)
    shape = (n_samples, n_joints)
    return Reference(dt=dt, q=rng.normal(size=shape), dq=rng.normal(size=shape),
                     ddq=rng.normal(size=shape))


def paper_gains(**kw):
    """Return the paper's gains (K 100,200,100; L 30,70,30; beta 0.6; shift 1), overridable."""
    args = {'K': K0, 'L': L0, 'beta': BETA0, 'shift': 1}
    args.update(kw)
    return JointGains.create(**args)


def run_trial(ctrl, states):
    """Command every sample with the given (q, dq) pairs; returns the torques."""
    ctrl.begin_trial()
    return np.array([ctrl.command(k, q, dq) for k, (q, dq) in enumerate(states)])


def random_states(ref, seed):
    """Seeded (q, dq) pairs, one per reference sample."""
    rng = np.random.default_rng(seed)
    return [(rng.normal(size=ref.n_joints), rng.normal(size=ref.n_joints))
            for _ in range(ref.n_samples)]


# ----------------------------------------------------------------------------- JointGains


def test_gains_create_accepts_paper_values():
    """The paper's gains build, scalar beta broadcasts, arrays are read-only."""
    g = paper_gains()
    np.testing.assert_array_equal(g.K, K0)
    np.testing.assert_array_equal(g.L, L0)
    np.testing.assert_array_equal(g.beta, [0.6, 0.6, 0.6])
    assert g.shift == 1 and isinstance(g.shift, int)
    with pytest.raises(ValueError):
        g.K[0] = 1.0


@pytest.mark.parametrize('beta', [0.0, -0.1, 2.0, 2.5, float('nan'), float('inf'),
                                  (0.6, 2.0, 0.6), (0.6, 0.6, 0.0)])
def test_gains_reject_bad_beta(beta):
    """A beta outside (0, 2) or non-finite is refused with a message naming beta."""
    with pytest.raises(IlcConfigError, match='beta'):
        paper_gains(beta=beta)


@pytest.mark.parametrize('name, value', [
    ('K', (100.0, -1.0, 100.0)), ('K', (0.0, 200.0, 100.0)), ('K', 0.0),
    ('K', (100.0, float('nan'), 100.0)),
    ('L', (30.0, 70.0, -30.0)), ('L', (30.0, 0.0, 30.0)), ('L', -5.0),
    ('L', (float('inf'), 70.0, 30.0)),
])
def test_gains_reject_non_positive_or_non_finite_k_l(name, value):
    """Zero, negative or non-finite K or L is refused with a message naming the gain."""
    with pytest.raises(IlcConfigError, match=f'^{name} '):
        paper_gains(**{name: value})


@pytest.mark.parametrize('name, value', [
    ('K', (100.0, 200.0)), ('K', (1.0, 2.0, 3.0, 4.0)), ('L', (30.0, 70.0)),
    ('beta', (0.6, 0.6)), ('beta', (0.6,) * 4), ('K', ()),
])
def test_gains_reject_wrong_length(name, value):
    """Vectors whose length is not n_joints are refused, naming the gain and the count."""
    with pytest.raises(IlcConfigError, match=f'^{name} must have 3 values'):
        paper_gains(**{name: value})


@pytest.mark.parametrize('shift', [-1, 1.5, 0.5, '1', -3])
def test_gains_reject_bad_shift(shift):
    """A negative or non-integer shift is refused with a message naming shift."""
    with pytest.raises(IlcConfigError, match='shift'):
        paper_gains(shift=shift)


@pytest.mark.parametrize('shift', [float('nan'), float('inf')])
def test_gains_reject_non_finite_shift(shift):
    """A NaN or infinite shift is refused with IlcConfigError naming shift."""
    with pytest.raises(IlcConfigError, match='shift'):
        paper_gains(shift=shift)


def test_gains_accept_integral_float_shift_and_zero():
    """A shift of 0 and an integral float (2.0) are accepted and stored as int."""
    assert paper_gains(shift=0).shift == 0
    g = paper_gains(shift=2.0)
    assert g.shift == 2 and isinstance(g.shift, int)


def test_config_error_is_ilc_and_value_error():
    """An IlcConfigError can be caught as IlcError or ValueError."""
    with pytest.raises(IlcError):
        paper_gains(beta=3.0)
    with pytest.raises(ValueError):
        paper_gains(beta=3.0)


# ----------------------------------------------------------------------------- kuc_update

H_HAND = np.array([[1.0, 10.0], [2.0, 20.0], [3.0, 30.0], [4.0, 40.0]])
TE_HAND = np.array([[0.5, -1.0], [1.0, -2.0], [2.0, -3.0], [4.0, -4.0]])
BETA_HAND = np.array([0.5, 1.5])


def test_kuc_update_shift0_hand_values():
    """With shift 0: H + beta T_e sample by sample (exact)."""
    out = kuc_update(H_HAND, TE_HAND, BETA_HAND, 0)
    expected = np.array([[1.25, 8.5], [2.5, 17.0], [4.0, 25.5], [6.0, 34.0]])
    np.testing.assert_array_equal(out, expected)


def test_kuc_update_shift1_hand_values():
    """With shift 1: H(k) + beta T_e(k+1); the last sample uses T_e(N) (exact)."""
    out = kuc_update(H_HAND, TE_HAND, BETA_HAND, 1)
    expected = np.array([[1.5, 7.0], [3.0, 15.5], [5.0, 24.0], [6.0, 34.0]])
    np.testing.assert_array_equal(out, expected)


def test_kuc_update_shift2_and_large_shift_pad_with_last():
    """A shift of 2 pads the last two samples with T_e(N); shift >= n uses T_e(N) everywhere."""
    out = kuc_update(H_HAND, TE_HAND, BETA_HAND, 2)
    expected = H_HAND + BETA_HAND * TE_HAND[[2, 3, 3, 3]]
    np.testing.assert_array_equal(out, expected)
    for shift in (4, 7):
        out = kuc_update(H_HAND, TE_HAND, BETA_HAND, shift)
        np.testing.assert_array_equal(out, H_HAND + BETA_HAND * TE_HAND[[3, 3, 3, 3]])


def test_kuc_update_does_not_mutate_inputs_and_checks_shape():
    """The inputs are left unchanged; mismatched shapes raise IlcDimensionError."""
    H, Te = H_HAND.copy(), TE_HAND.copy()
    kuc_update(H, Te, BETA_HAND, 1)
    np.testing.assert_array_equal(H, H_HAND)
    np.testing.assert_array_equal(Te, TE_HAND)
    with pytest.raises(IlcDimensionError):
        kuc_update(H_HAND, TE_HAND[:-1], BETA_HAND, 1)


# ----------------------------------------------------------------------------- controller


def test_command_torque_is_pd_plus_feedforward():
    """T(k) = K (q_d - q) + L (dq_d - dq) + H(k), to rounding."""
    ref = small_reference()
    rng = np.random.default_rng(1)
    H = rng.normal(size=(ref.n_samples, 3)) * 10
    g = paper_gains()
    ctrl = JointLearningController(ref, g, H=H)
    states = random_states(ref, 2)
    torques = run_trial(ctrl, states)
    for k, (q, dq) in enumerate(states):
        expected = np.array(K0) * (ref.q[k] - q) + np.array(L0) * (ref.dq[k] - dq) + H[k]
        np.testing.assert_allclose(torques[k], expected, rtol=1e-14, atol=1e-12)
    assert ctrl.trial_complete


def test_command_before_begin_trial_raises():
    """command() with no trial running raises IlcValueError."""
    ctrl = JointLearningController(small_reference(), paper_gains())
    assert not ctrl.in_trial and ctrl.next_sample is None
    with pytest.raises(IlcValueError, match='no trial'):
        ctrl.command(0, np.zeros(3), np.zeros(3))


@pytest.mark.parametrize('k', [1, 2, -1])
def test_command_out_of_order_raises_and_stores_nothing(k):
    """A sample other than the next one raises; the expected sample is unchanged."""
    ref = small_reference()
    ctrl = JointLearningController(ref, paper_gains())
    ctrl.begin_trial()
    with pytest.raises(IlcValueError, match='out of order'):
        ctrl.command(k, np.zeros(3), np.zeros(3))
    assert ctrl.next_sample == 0
    ctrl.command(0, np.zeros(3), np.zeros(3))
    with pytest.raises(IlcValueError, match='out of order'):
        ctrl.command(0, np.zeros(3), np.zeros(3))   # a duplicate
    assert ctrl.next_sample == 1


def test_command_non_finite_state_raises_and_stores_nothing():
    """A NaN joint state raises IlcValueError and the sample can be retried."""
    ref = small_reference()
    ctrl = JointLearningController(ref, paper_gains())
    ctrl.begin_trial()
    with pytest.raises(IlcValueError, match='not finite'):
        ctrl.command(0, np.array([0.0, np.nan, 0.0]), np.zeros(3))
    assert ctrl.next_sample == 0
    ctrl.command(0, ref.q[0], ref.dq[0])
    assert ctrl.next_sample == 1


@pytest.mark.parametrize('q', [0.5, np.array([0.5]), np.zeros((3, 3))])
def test_command_wrong_shape_state_raises_ilc_value_error(q):
    """A q of the wrong shape raises IlcValueError (the docstring's contract)."""
    ctrl = JointLearningController(small_reference(), paper_gains())
    ctrl.begin_trial()
    with pytest.raises(IlcValueError):
        ctrl.command(0, q, np.zeros(3))


@pytest.mark.parametrize('bad', [np.nan, np.inf, -np.inf])
def test_non_finite_initial_h_rejected(bad):
    """A non-finite initial H is refused."""
    ref = small_reference()
    H = np.zeros((ref.n_samples, 3))
    H[2, 1] = bad
    with pytest.raises(IlcValueError, match='NaN or Inf'):
        JointLearningController(ref, paper_gains(), H=H)


def test_wrong_shape_initial_h_rejected():
    """An initial H of the wrong shape is refused."""
    ref = small_reference()
    with pytest.raises(IlcDimensionError):
        JointLearningController(ref, paper_gains(), H=np.zeros((ref.n_samples + 1, 3)))


def test_finish_trial_updates_h_exactly_as_kuc_update():
    """finish_trial records e, de, T_e, T, H and sets H = kuc_update(H, T_e, beta, shift)."""
    ref = small_reference(n_samples=7)
    rng = np.random.default_rng(3)
    H0 = rng.normal(size=(7, 3))
    for shift in (0, 1, 3):
        g = paper_gains(beta=(0.3, 0.6, 1.7), shift=shift)
        ctrl = JointLearningController(ref, g, H=H0, iteration=4)
        states = random_states(ref, 4)
        torques = run_trial(ctrl, states)
        record = ctrl.finish_trial()
        q = np.array([s[0] for s in states])
        dq = np.array([s[1] for s in states])
        np.testing.assert_array_equal(record.e, ref.q - q)
        np.testing.assert_array_equal(record.de, ref.dq - dq)
        Te = g.K * (ref.q - q) + g.L * (ref.dq - dq)
        np.testing.assert_allclose(record.Te, Te, rtol=1e-14, atol=1e-12)
        np.testing.assert_array_equal(record.T, torques)     # exactly what was commanded
        np.testing.assert_allclose(record.T, record.Te + H0, rtol=1e-13, atol=1e-12)
        np.testing.assert_array_equal(record.H, H0)
        assert record.iteration == 4 and ctrl.iteration == 5
        np.testing.assert_array_equal(ctrl.H, kuc_update(H0, record.Te, g.beta, shift))
        assert not ctrl.in_trial


def test_close_trial_then_learn_matches_finish_trial():
    """close_trial leaves H alone; learn then applies the same update as finish_trial."""
    ref = small_reference(n_samples=6)
    H0 = np.random.default_rng(5).normal(size=(6, 3))
    states = random_states(ref, 6)
    a = JointLearningController(ref, paper_gains(), H=H0)
    b = JointLearningController(ref, paper_gains(), H=H0)
    run_trial(a, states)
    run_trial(b, states)
    rec_a = a.finish_trial()
    rec_b = b.close_trial()
    np.testing.assert_array_equal(b.H, H0)
    assert b.iteration == 1 and not b.in_trial
    H_next = b.learn(rec_b)
    np.testing.assert_array_equal(H_next, a.H)
    np.testing.assert_array_equal(b.H, a.H)
    np.testing.assert_array_equal(rec_b.Te, rec_a.Te)
    assert a.iteration == b.iteration == 2


def test_close_incomplete_trial_raises():
    """close_trial before every sample was commanded raises; the trial keeps running."""
    ref = small_reference()
    ctrl = JointLearningController(ref, paper_gains())
    ctrl.begin_trial()
    ctrl.command(0, np.zeros(3), np.zeros(3))
    with pytest.raises(IlcValueError, match='incomplete'):
        ctrl.close_trial()
    with pytest.raises(IlcValueError, match='incomplete'):
        ctrl.finish_trial()
    assert ctrl.in_trial and ctrl.next_sample == 1


def test_learn_without_update_keeps_h_advances_iteration():
    """learn(update=False) / finish_trial(learn=False) count the trial but keep H."""
    ref = small_reference()
    H0 = np.random.default_rng(7).normal(size=(ref.n_samples, 3))
    ctrl = JointLearningController(ref, paper_gains(), H=H0, iteration=10)
    run_trial(ctrl, random_states(ref, 8))
    rec = ctrl.close_trial()
    ctrl.learn(rec, update=False)
    np.testing.assert_array_equal(ctrl.H, H0)
    assert ctrl.iteration == 11
    run_trial(ctrl, random_states(ref, 9))
    ctrl.finish_trial(learn=False)
    np.testing.assert_array_equal(ctrl.H, H0)
    assert ctrl.iteration == 12


def test_abort_trial_keeps_h_and_iteration():
    """abort_trial discards the trial: H and the iteration are unchanged, no trial runs."""
    ref = small_reference()
    H0 = np.random.default_rng(10).normal(size=(ref.n_samples, 3))
    ctrl = JointLearningController(ref, paper_gains(), H=H0, iteration=3)
    ctrl.begin_trial()
    ctrl.command(0, np.ones(3), np.ones(3))
    ctrl.command(1, np.ones(3), np.ones(3))
    ctrl.abort_trial()
    assert not ctrl.in_trial and ctrl.iteration == 3
    np.testing.assert_array_equal(ctrl.H, H0)
    with pytest.raises(IlcValueError):
        ctrl.command(2, np.ones(3), np.ones(3))
    # A new trial starts again from sample 0 and learns normally.
    states = random_states(ref, 11)
    run_trial(ctrl, states)
    rec = ctrl.finish_trial()
    assert rec.iteration == 3 and ctrl.iteration == 4
    np.testing.assert_array_equal(ctrl.H, kuc_update(H0, rec.Te, ctrl.gains.beta, 1))


def test_gains_set_mid_trial_apply_at_next_begin_trial():
    """New gains given mid-trial leave that trial's torques and update alone."""
    ref = small_reference()
    g1 = paper_gains()
    g2 = paper_gains(K=(1.0, 2.0, 3.0), L=(4.0, 5.0, 6.0), beta=1.5, shift=0)
    ctrl = JointLearningController(ref, g1)
    q, dq = np.full(3, 0.25), np.full(3, -0.5)

    def torque(g, k):
        return g.K * (ref.q[k] - q) + g.L * (ref.dq[k] - dq)

    ctrl.begin_trial()
    np.testing.assert_allclose(ctrl.command(0, q, dq), torque(g1, 0), rtol=1e-14)
    ctrl.set_gains(g2)
    assert ctrl.gains_pending and ctrl.gains is g1
    for k in range(1, ref.n_samples):
        np.testing.assert_allclose(ctrl.command(k, q, dq), torque(g1, k), rtol=1e-14)
    rec = ctrl.finish_trial()
    np.testing.assert_array_equal(ctrl.H, kuc_update(np.zeros_like(rec.Te), rec.Te, g1.beta, 1))
    assert ctrl.gains_pending
    H1 = ctrl.H.copy()
    ctrl.begin_trial()
    assert ctrl.gains is g2 and not ctrl.gains_pending
    np.testing.assert_allclose(ctrl.command(0, q, dq), torque(g2, 0) + H1[0], rtol=1e-14)


def test_gains_set_between_trials_apply_immediately():
    """Outside a trial, set_gains takes effect at once."""
    ref = small_reference()
    g2 = paper_gains(beta=1.2)
    ctrl = JointLearningController(ref, paper_gains())
    ctrl.set_gains(g2)
    assert ctrl.gains is g2 and not ctrl.gains_pending


def test_learn_uses_the_gains_the_trial_ran_with():
    """learn() after close_trial uses the beta/shift in force during the trial."""
    ref = small_reference()
    g1, g2 = paper_gains(), paper_gains(beta=1.5, shift=0)
    ctrl = JointLearningController(ref, g1)
    run_trial(ctrl, random_states(ref, 12))
    rec = ctrl.close_trial()
    ctrl.set_gains(g2)
    ctrl.learn(rec)
    np.testing.assert_array_equal(ctrl.H, kuc_update(rec.H, rec.Te, g1.beta, g1.shift))


def test_reset_forgets_h_and_iteration():
    """reset: H = 0, iteration 1, no trial running."""
    ref = small_reference()
    ctrl = JointLearningController(ref, paper_gains(), H=np.ones((ref.n_samples, 3)), iteration=9)
    ctrl.begin_trial()
    ctrl.command(0, np.zeros(3), np.zeros(3))
    ctrl.reset()
    np.testing.assert_array_equal(ctrl.H, np.zeros((ref.n_samples, 3)))
    assert ctrl.iteration == 1 and not ctrl.in_trial


# ----------------------------------------------------------------------------- scalar ILC


def _unit_mass_reference(dt=0.01, n=101, w=2.0 * np.pi):
    t = np.arange(n) * dt
    return Reference(dt=dt, q=np.sin(w * t)[:, None], dq=(w * np.cos(w * t))[:, None],
                     ddq=(-w * w * np.sin(w * t))[:, None])


def _zoh_unit_mass(x, v, u, dt):
    """Exact zero-order-hold step of m ddx = u with m = 1."""
    return x + dt * v + 0.5 * dt * dt * u, v + dt * u


def test_scalar_ilc_converges_to_the_needed_torque():
    """Unit mass, K 100, L 20, beta 0.6, shift 1: sum T_e^2 falls monotonically, H -> u*.

    u* is the ZOH torque that makes T_e(k+1) = 0 for every k, solved sample by sample here;
    it is close to m ddq_d at mid-sample (the torque a unit mass needs).
    """
    K, L, dt = 100.0, 20.0, 0.01
    ref = _unit_mass_reference(dt)
    n = ref.n_samples
    ctrl = JointLearningController(ref, JointGains.create(K, L, 0.6, shift=1, n=1))
    sums = []
    for _ in range(250):
        x, v = ref.q[0].copy(), ref.dq[0].copy()
        ctrl.begin_trial()
        for k in range(n):
            tau = ctrl.command(k, x, v)
            if k < n - 1:
                x, v = _zoh_unit_mass(x, v, tau, dt)
        sums.append(float(np.sum(ctrl.finish_trial().Te ** 2)))
    sums = np.array(sums)
    assert np.all(np.diff(sums) < 0), sums
    assert sums[-1] < 1e-14 * sums[0]
    # Independent u*: K e(k+1) + L de(k+1) = 0 with the exact ZOH step.
    x, v, u_star = ref.q[0, 0], ref.dq[0, 0], np.zeros(n - 1)
    gain = K * dt * dt / 2.0 + L * dt
    for k in range(n - 1):
        u_star[k] = (K * (ref.q[k + 1, 0] - x - dt * v) + L * (ref.dq[k + 1, 0] - v)) / gain
        x, v = _zoh_unit_mass(x, v, u_star[k], dt)
    np.testing.assert_allclose(ctrl.H[:-1, 0], u_star, rtol=0, atol=1e-7)
    w = 2.0 * np.pi
    mid = -w * w * np.sin(w * (ref.times[:-1] + dt / 2))
    np.testing.assert_allclose(ctrl.H[:-1, 0], mid, rtol=0, atol=0.03)


# ----------------------------------------------------------------------------- metrics


def test_trial_metrics_hand_values():
    """rms/sums over 0..N; peak and saturation over applied samples 0..N-1 only."""
    e = np.array([[3.0, 0.0], [4.0, 1.0], [0.0, -1.0], [0.0, 1.0]])
    de = np.array([[1.0, 2.0], [1.0, 2.0], [1.0, 2.0], [1.0, -2.0]])
    H = np.array([[1.0, 0.0], [2.0, 0.0], [0.0, 3.0], [0.0, 4.0]])
    Te = np.array([[0.5, 1.0], [0.5, 1.0], [0.0, 1.0], [1.0, 1.0]])
    T = np.array([[-12.0, 5.0], [10.0, 6.0], [11.0, -7.0], [500.0, -900.0]])   # last: unused
    limits = (10.0, 6.5)
    m = trial_metrics(e, de, H, Te, T, limits)
    assert set(m) == set(METRIC_NAMES)
    np.testing.assert_allclose(m['rms_e'], [np.sqrt(25.0 / 4.0), np.sqrt(3.0 / 4.0)], rtol=1e-15)
    np.testing.assert_allclose(m['rms_de'], [1.0, 2.0], rtol=1e-15)
    np.testing.assert_array_equal(m['sum_H2'], [5.0, 25.0])
    np.testing.assert_array_equal(m['sum_Te2'], [1.5, 4.0])
    np.testing.assert_array_equal(m['peak_torque'], [12.0, 7.0])
    # |T| > limit strictly: joint 1 has 12 and 11 (10 equals the limit), joint 2 has 7.
    np.testing.assert_array_equal(m['saturated_samples'], [2.0, 1.0])


def test_record_metrics_matches_trial_metrics():
    """record_metrics of a controller's record equals trial_metrics of its arrays."""
    ref = small_reference()
    ctrl = JointLearningController(ref, paper_gains())
    run_trial(ctrl, random_states(ref, 13))
    rec = ctrl.finish_trial()
    a = record_metrics(rec, (97.6, 186.4, 89.4))
    b = trial_metrics(rec.e, rec.de, rec.H, rec.Te, rec.T, (97.6, 186.4, 89.4))
    for name in METRIC_NAMES:
        np.testing.assert_array_equal(a[name], b[name])
        assert a[name].shape == (3,)


def test_command_values_on_floats_is_command_bit_for_bit():
    # The nodes' path (tuples of floats off the wire): the same torques, records and errors.
    ref = small_reference(n_samples=40)
    H = np.random.default_rng(3).normal(size=(40, 3))
    a = JointLearningController(ref, paper_gains(), H=H)
    b = JointLearningController(ref, paper_gains(), H=H)
    states = random_states(ref, 4)
    want = run_trial(a, states)
    b.begin_trial()
    got = [b.command_values(k, tuple(q.tolist()), tuple(dq.tolist()))
           for k, (q, dq) in enumerate(states)]
    assert all(type(t) is tuple for t in got)
    assert np.array(got).tobytes() == want.tobytes()
    ra, rb = a.close_trial(), b.close_trial()
    for field in ('e', 'de', 'H', 'Te', 'T'):
        assert getattr(ra, field).tobytes() == getattr(rb, field).tobytes()
    b.begin_trial()
    with pytest.raises(IlcValueError, match='not finite'):
        b.command_values(0, (np.nan, 0.0, 0.0), (0.0, 0.0, 0.0))
    with pytest.raises(IlcValueError, match='shape'):
        b.command_values(0, (0.0, 0.0), (0.0, 0.0, 0.0))
    with pytest.raises(IlcValueError, match='out of order'):
        b.command_values(1, (0.0,) * 3, (0.0,) * 3)
    assert b.next_sample == 0                         # nothing stored
    t = b.command_values(0, np.zeros(3), np.zeros(3))  # ndarrays: command()'s path
    assert isinstance(t, np.ndarray) and b.next_sample == 1
