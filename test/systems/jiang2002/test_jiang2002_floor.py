"""Issue 9: the first-second transient, the error floor and its hold (Jiang-Unbehauen).

Seeded in-process batch runs (about 15 s in all). See the README, "Issue 9".
"""

import numpy as np
import pytest

from ilc_ros.core.errors import IlcConfigError
from ilc_ros.core.models.camera import image_jacobian, theta_inverse
from ilc_ros.systems.jiang2002.core import batch as batch_module
from ilc_ros.systems.jiang2002.core.batch import (image_error_metrics, random_initial_points,
                                                  run_visual_batch, VisualExperiment)
from ilc_ros.systems.jiang2002.core.law import (iteration_contraction, kernel_check,
                                                SingularJacobian, time_axis_positive_real,
                                                VisualIlcConfig, VisualLearningController,
                                                VisualTrialRecord)

F_PX, KD, DT = 1600.0, 10.0, 0.02
VARIANT = {'feedforward': 'reference', 'learning_shift': 1, 'delta_smooth': 1e-5}


def errors(recs):
    """Return the rms image error for t >= 1 s (px), per trial; NaN for a trial not completed.

    Whatever the record of a stopped trial holds, it is no error figure: NaN fails every
    comparison, so a stopped trial can never pass for a small error.
    """
    return np.array([image_error_metrics(r, DT)['rms_px_after'] if r.completed else np.nan
                     for r in recs])


def min_dets(recs):
    return np.array([image_error_metrics(r, DT)['min_det'] for r in recs])


def fig4b_rms(rec, coords=slice(0, 2)):
    """Return the rms over the trial of s(t) - s(0) exp(-K_d t) (px), point 1 by default."""
    s = rec.s * F_PX
    t = np.arange(len(s)) * DT
    return float(np.sqrt(np.mean((s - s[0][None] * np.exp(-KD * t)[:, None])[:, coords] ** 2)))


class PreFixLaw:
    """The paper's law as the code stood before issue 9, written again here (paper settings).

    Independent of :class:`VisualLearningController`, in the pre-fix code's operations and
    their order: the depth step of sample k pairs s_D(k) with the twist T'(k-1) and the points
    x(k), and is stored on P-hat(k) (one sample late); no relative monitor. Only the paper's
    defaults (normalized coordinates, kernel (13), exponential deadzone, learned depths used
    from the previous trial); the interface ``run_visual_batch`` needs.
    """

    def __init__(self, p_d, cfg):
        self.cfg, self.p_d = cfg, np.array(p_d, dtype=float)
        n = self.n_samples = len(self.p_d)
        self.u_l, self.W = np.zeros((n, 6)), np.zeros((n, 6))
        self.prior = np.asarray(cfg.prior, dtype=float)
        self.P_hat = np.repeat(self.prior[None], n, axis=0)
        self.eps = cfg.eps0 * np.exp(-cfg.Kd * (np.arange(n) * cfg.dt))
        self.iteration = 1

    def begin_trial(self):
        n = self.n_samples
        self.buf = {'s': np.zeros((n, 6)), 's_delta': np.zeros((n, 6)),
                    'twist': np.zeros((n, 6)), 'det_J': np.zeros(n), 'depth_est': np.zeros((n, 3)),
                    'u_l': self.u_l.copy(), 'W': self.W.copy(), 'P_hat': self.P_hat.copy()}
        self.Vp = np.zeros(6)

    def command(self, k, xy, R, p_origin, Z_true=None):
        cfg, b = self.cfg, self.buf
        xy = np.asarray(xy, dtype=float).reshape(3, 2)
        s = self.p_d[k] - xy.reshape(6)
        eps = self.eps[k]
        s_d = s - eps * np.clip(s / eps, -1.0, 1.0)
        W_k = cfg.a * self.W[k] + (1 - cfg.a) * s_d
        u_l = self.u_l[k] + cfg.gain * W_k
        Rz, Z_o, Vp = np.asarray(R, dtype=float)[2], float(p_origin[2]), self.Vp
        g = np.array([s_d[2 * j] * (Vp[0] - xy[j, 0] * Vp[2])
                      + s_d[2 * j + 1] * (Vp[1] - xy[j, 1] * Vp[2]) for j in range(3)])
        P_hat = self.P_hat[k].copy()
        for j in range(3):
            d = g[j] * Rz / Z_o ** 2
            cand = P_hat[j] + cfg.G * d
            hi, lo = self.prior[j] + cfg.box, self.prior[j] - cfg.box
            cand = np.where((cand > hi) & (d > 0), hi, cand)
            P_hat[j] = np.where((cand < lo) & (d < 0), lo, cand)
        inv_Z = 1.0 / Z_o - (self.P_hat[k] @ Rz) / Z_o ** 2 - cfg.delta_max * np.sign(g)
        Z_hat = 1.0 / inv_Z
        J = image_jacobian(xy, Z_hat)
        det = abs(np.linalg.det(J))
        b['s'][k], b['s_delta'][k], b['det_J'][k], b['depth_est'][k] = s, s_d, det, Z_hat
        if np.any(inv_Z <= 0) or not det > cfg.det_min:
            raise SingularJacobian(f'pre-fix law stopped at sample {k}')
        twist_prime = np.linalg.solve(J, u_l + cfg.Kd * s)
        b['u_l'][k], b['W'][k], b['P_hat'][k] = u_l, W_k, P_hat
        b['twist'][k] = twist = theta_inverse(p_origin) @ twist_prime
        self.Vp = twist_prime
        return twist

    def end_trial(self, completed=True, reason=''):
        b = self.buf
        rec = VisualTrialRecord(self.iteration, b['s'], b['s_delta'], b['twist'], b['det_J'],
                                b['depth_est'], completed=completed, stop_reason=reason)
        rec.extra['P_hat'] = b['P_hat']
        if completed:
            self.u_l, self.W, self.P_hat = b['u_l'], b['W'], b['P_hat']
            self.iteration += 1
        return rec


def test_legacy_pairing_reproduces_the_code_before_the_fix(monkeypatch):
    """depth_pairing='legacy' runs the pre-fix law: equal to it run again here, bit for bit.

    Both run in this process, so they take the same floating-point paths; the figures
    themselves (4.596, 2.342, 0.746, 0.307, 0.126 px) vary with the CPU's paths from trial 2
    on (see the README, "Reproducibility across machines") and are not pinned.
    """
    cfg = VisualIlcConfig(depth_pairing='legacy', det_rel_min=0.0)
    legacy = run_visual_batch(VisualExperiment(config=cfg, n_iterations=5))
    aligned = run_visual_batch(VisualExperiment(config=VisualIlcConfig(det_rel_min=0.0),
                                                n_iterations=5))
    monkeypatch.setattr(batch_module, 'VisualLearningController', PreFixLaw)
    before = run_visual_batch(VisualExperiment(config=cfg, n_iterations=5))
    assert all(r.completed for r in legacy + before)
    for new, old in zip(legacy, before):
        for name in ('s', 'twist', 'det_J', 'depth_est'):
            np.testing.assert_array_equal(getattr(new, name), getattr(old, name), err_msg=name)
        np.testing.assert_array_equal(new.extra['P_hat'], old.extra['P_hat'])
    # Not vacuous: the aligned step is another law (trial 2 on differs by far more than the
    # spread across machines, 2e-6 at trial 2).
    e_leg, e_al = errors(legacy), errors(aligned)
    assert e_leg[0] == e_al[0]                 # trial 1 learns nothing from the depth step yet
    assert np.all(np.abs(e_leg[1:] / e_al[1:] - 1) > 1e-3), (e_leg, e_al)


def test_depth_step_goes_to_the_estimate_that_produced_the_twist():
    """The step from s_D(k) and T'(k-1) lands on P-hat(k-1) (aligned), P-hat(k) (legacy)."""
    n = 6
    p_d = np.tile([0.02, 0.01, 0.05, 0.0, 0.0, 0.06], (n, 1)) + np.linspace(0, 0.03, n)[:, None]
    xy = np.array([[0.0, 0.0], [0.05, 0.0], [0.0, 0.05]])
    R, p = np.eye(3), np.array([0.0, 0.0, 1.0])
    changed = {}
    for pairing in ('aligned', 'legacy'):
        ctrl = VisualLearningController(p_d, VisualIlcConfig(eps0=1e-6, depth_pairing=pairing,
                                                             det_rel_min=0.0, det_min=0.0))
        ctrl.begin_trial()
        for k in range(n):
            ctrl.command(k, xy, R, p)
        rec = ctrl.end_trial()
        step = np.abs(rec.extra['P_hat'] - ctrl.prior[None]).sum(axis=(1, 2))
        changed[pairing] = np.nonzero(step > 0)[0].tolist()
    # T'(0) is the first nonzero twist; it shows in s_D(1): aligned steps P-hat(0..n-2),
    # legacy steps P-hat(1..n-1) (k = 0 has no previous twist).
    assert changed['aligned'] == list(range(n - 1))
    assert changed['legacy'] == list(range(1, n))


def test_feedforward_is_the_forward_difference_of_the_taught_trajectory():
    """u_l(t, 0) = (p_d(k+1) - p_d(k)) / dt: the twist held over [t_k, t_k+1) reaches p_d(k+1)."""
    p_d = np.cumsum(np.arange(30).reshape(5, 6) * 1e-3, axis=0)
    ctrl = VisualLearningController(p_d, VisualIlcConfig(feedforward='reference'))
    np.testing.assert_allclose(ctrl.u_ff[:-1], np.diff(p_d, axis=0) / 0.02)
    np.testing.assert_allclose(ctrl.u_ff[-1], ctrl.u_ff[-2])
    assert not np.any(VisualLearningController(p_d, VisualIlcConfig()).u_ff)


def test_fig4b_follows_the_exponential_with_feedforward():
    """Trial 5: s(t) follows s(0) exp(-K_d t) within 1 px rms; the paper's u_l(t, 0) = 0 cannot.

    With u_l(t, 0) = 0 the error inside the deadzone is never learned (s_D = 0 there): the lag
    dp_d/dt / K_d of ~15 px stays at 0.05-0.3 s (and the depth learning then swings).
    """
    for seed in (0, 1):
        var = run_visual_batch(VisualExperiment(config=VisualIlcConfig(**VARIANT),
                                                n_iterations=5, seed=seed))
        assert fig4b_rms(var[4]) < 1.0 and fig4b_rms(var[4], slice(0, 6)) < 1.0
        assert all(r.completed for r in var)
    paper = run_visual_batch(VisualExperiment(n_iterations=5, seed=0))
    assert paper[4].completed and fig4b_rms(paper[4]) > 2.0


def test_floor_by_trial_10_and_no_relapse():
    """Paper's settings + u_l(t, 0) = dp_d/dt: <= 0.01 px by trial 10, no relapse.

    No trial worse than 1.5x the one before, det J-hat within 0.5x of the first trial's; the
    paper's u_l(t, 0) = 0 misses it.
    """
    for kw in ({'feedforward': 'reference'}, VARIANT):
        recs = run_visual_batch(VisualExperiment(config=VisualIlcConfig(**kw), n_iterations=10))
        e, d = errors(recs), min_dets(recs)
        assert all(r.completed for r in recs)
        assert e[9] <= 0.01, e
        assert np.all(e[1:] <= 1.5 * e[:-1]), e
        assert d.min() >= 0.5 * d[0], d
    paper = run_visual_batch(VisualExperiment(n_iterations=10))
    ep, dp = errors(paper), min_dets(paper)
    assert ep[9] > 0.02 and dp.min() < 0.1 * dp[0]


def test_variant_holds_the_floor_for_60_trials_and_the_paper_law_drifts():
    """The variant: <= 0.01 px from trial 10 to 60, last 5 within 3x of the best of 5-15.

    The variant's figures are robust (1e-12 across perturbations and BLAS kernels: its robust
    term has no sign switch); feedforward alone is not (3 %).
    """
    e = errors(run_visual_batch(VisualExperiment(config=VisualIlcConfig(**VARIANT),
                                                 n_iterations=60, seed=2)))
    assert e[9:].max() <= 0.01, e
    assert e[55:].max() <= 3 * e[4:15].min(), e
    ff_recs = run_visual_batch(VisualExperiment(
        config=VisualIlcConfig(feedforward='reference'), n_iterations=40, seed=2))
    ff = errors(ff_recs)
    assert all(r.completed for r in ff_recs[:10])
    # The same-sample memory of (13) drifts: 30x measured (29.6-30.4x over 1e-12 perturbations
    # and BLAS kernels); a trial stopped on the way has no figure and is left out.
    assert np.nanmax(ff[10:]) > 5 * ff[9]
    assert all(r.completed or r.stop_reason for r in ff_recs)


@pytest.mark.long          # 15 s: two 60-trial runs
def test_float32_features_change_the_variant_by_less_than_5_percent():
    """Rounding the measured pixels to float32 (PolygonStamped): < 5 % per trial, 60 trials."""
    runs = [errors(run_visual_batch(VisualExperiment(config=VisualIlcConfig(**VARIANT),
                                                     n_iterations=60, seed=1,
                                                     float32_features=f32)))
            for f32 in (False, True)]
    rel = np.abs(runs[1] - runs[0]) / runs[0]
    assert not np.isnan(rel).any()             # every trial of both runs completed
    assert rel.max() < 0.05, rel.max()


def test_one_sample_lead_is_positive_real_along_the_trial():
    """Discrete form: with the one-sample lead the update is positive real along the trial.

    The map stored input -> error is positive real and every frequency contracts; the
    same-sample storage grows above ~6 Hz. Along the iteration axis the previous-trial kernel
    is not positive real (the paper's Lemma does not cover it).
    """
    cfg = VisualIlcConfig()
    assert time_axis_positive_real(cfg, 1)[0]
    assert not time_axis_positive_real(cfg, 0)[0]
    w = np.linspace(0.0, np.pi, 400)
    lead, same = iteration_contraction(cfg, 1, omega=w), iteration_contraction(cfg, 0, omega=w)
    assert lead.max() < 0.9 and same.max() > 1.1
    assert 5.0 < w[np.argmax(same > 1.0)] / (2 * np.pi * cfg.dt) < 7.0
    assert not kernel_check('lowpass', cfg.a, 'previous')[0]


def test_robust_term_boundary_layer():
    """delta_smooth = 0: sgn(g) (the paper); > 0: linear below e |v|, saturated above."""
    ctrl = VisualLearningController(np.zeros((3, 6)), VisualIlcConfig(delta_smooth=1e-5))
    g, v = np.array([-1e-3, 2e-7, 0.0]), np.array([0.1, 0.1, 0.1])
    np.testing.assert_allclose(ctrl._robust_sign(g, v), [-1.0, 0.2, 0.0])
    paper = VisualLearningController(np.zeros((3, 6)), VisualIlcConfig())
    np.testing.assert_allclose(paper._robust_sign(g, v), [-1.0, 1.0, 0.0])
    with pytest.raises(IlcConfigError):
        VisualIlcConfig(delta_smooth=-1.0).validate()


def test_random_prior_and_relative_singularity_threshold():
    """Initial estimates drawn inside the box (seeded); det_rel_min stops relative to the prior."""
    cfg = VisualIlcConfig(box=0.2)
    a, b = random_initial_points(cfg, 3), random_initial_points(cfg, 3)
    np.testing.assert_array_equal(a, b)
    assert np.all(np.abs(a - np.asarray(cfg.prior)) <= 0.2)
    assert not np.allclose(a, random_initial_points(cfg, 4))
    with pytest.raises(IlcConfigError, match='inside the prior box'):
        VisualIlcConfig(initial_points=tuple(map(tuple, (a + 1.0).tolist()))).validate()
    recs = run_visual_batch(VisualExperiment(config=cfg, n_iterations=1, seed=3,
                                             random_prior=True))
    assert np.allclose(recs[0].extra['P_hat'][-1], a)      # the last sample is never stepped
    xy = [[0.0, 0.0], [0.1, 0.0], [0.0, 0.1]]
    moved = np.asarray(VisualIlcConfig().prior) + [[0, 0, 0.05], [0, 0, -0.05], [0, 0, 0.05]]

    def second_sample(det_rel_min):
        ctrl = VisualLearningController(np.zeros((2, 6)), VisualIlcConfig(
            det_rel_min=det_rel_min, det_min=0.0))
        ctrl.P_hat[1] = moved
        ctrl.begin_trial()
        ctrl.command(0, xy, np.eye(3), [0.0, 0.0, 1.0])
        assert ctrl._buf['det_rel'][0] == pytest.approx(1.0)     # the prior itself: ratio 1
        ctrl.command(1, xy, np.eye(3), [0.0, 0.0, 1.0])
        return ctrl._buf['det_rel'][1]
    ratio = second_sample(1e-9)
    assert 0.0 < ratio < 0.999
    second_sample(0.99 * ratio)
    with pytest.raises(SingularJacobian, match='at the prior'):
        second_sample(1.01 * ratio)


def test_a_stopped_trial_is_not_learned_from():
    """A trial stopped by the monitor leaves u_l, W and the estimates as they were."""
    p_d = np.tile([0.02, 0.01, 0.05, 0.0, 0.0, 0.06], (4, 1))
    ctrl = VisualLearningController(p_d, VisualIlcConfig(eps0=1e-6, det_min=0.0))
    xy = np.array([[0.0, 0.0], [0.05, 0.0], [0.0, 0.05]])
    before = (ctrl.u_l.copy(), ctrl.W.copy(), ctrl.P_hat.copy())
    ctrl.begin_trial()
    ctrl.command(0, xy, np.eye(3), [0.0, 0.0, 1.0])
    ctrl.command(1, xy, np.eye(3), [0.0, 0.0, 1.0])
    with pytest.raises(SingularJacobian):
        ctrl.command(2, [[0.1, 0.1]] * 3, np.eye(3), [0.0, 0.0, 1.0])
    rec = ctrl.end_trial(completed=False, reason='stopped')
    assert not rec.completed and ctrl.iteration == 1
    for a, b in zip(before, (ctrl.u_l, ctrl.W, ctrl.P_hat)):
        np.testing.assert_array_equal(a, b)
