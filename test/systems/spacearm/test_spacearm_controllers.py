"""The adaptive, computed-torque and ILC controllers on the free-floating plant."""

import numpy as np
import pytest

from ilc_ros.core.errors import IlcConfigError, IlcDimensionError, IlcValueError
from ilc_ros.core.joint_space.controller import JointLearningController, kuc_update
from ilc_ros.systems.spacearm.core.batch import make_setup, run_trial, SpaceArmExperiment
from ilc_ros.systems.spacearm.core.controllers import (
    AdaptationRunaway, AdaptiveGains, default_ilc_gains, LyapunovMonitor,
    SpaceArmAdaptiveController)
from ilc_ros.systems.spacearm.core.metrics import attitude_angles
from ilc_ros.systems.spacearm.core.model import SpaceArmParams
from ilc_ros.systems.spacearm.core.plant import SpaceArmPlant
from ilc_ros.systems.spacearm.core.reduced import parameters_of, SpaceArmControlModel
from ilc_ros.systems.spacearm.core.trajectory import sample_reference

SHORT = {'t_f': 2.0, 'arm_delta': (0.02, -0.15, 0.2)}     # short trials, gentle motion


def _rms_arm(log, reference):
    return float(np.sqrt(np.mean((log.arm_q - reference.q[:, 3:]) ** 2)))


def _run(exp, **kw):
    setup = make_setup(exp, **kw)
    record, log = run_trial(setup.plant, setup.controller, setup.reference)
    return setup, record, log


def test_computed_torque_with_the_true_model_tracks_to_discretization():
    """Closed form: with the true parameters and e(0) = 0 the error is zero but for ZOH."""
    exp = SpaceArmExperiment(controller='computed_torque', monitor=False, **SHORT)
    setup = make_setup(exp)
    true = SpaceArmAdaptiveController(setup.reference, setup.model, exp.gains(),
                                      setup.theta_true)
    _, log_true = run_trial(setup.plant, true, setup.reference)
    _, _, log_nominal = _run(exp)
    exact, wrong = _rms_arm(log_true, setup.reference), _rms_arm(log_nominal, setup.reference)
    assert exact < 1e-5                       # rad
    assert wrong > 100 * exact
    assert attitude_angles(log_true.quaternion).max() < 1e-5


def test_lyapunov_function_does_not_increase_beyond_discretization():
    """V = 1/2 s^T M s + 1/2 theta~^T Gamma^-1 theta~ falls; its rare rises are O(dt^2).

    In continuous time dV/dt = -s^T K_D s <= 0. Sampled with a zero-order hold, V may rise by
    O(dt^2) per sample: the largest rise falls about 4x when dt halves, and the sum of all rises
    stays far below the total fall.
    """
    rises = {}
    for dt in (0.01, 0.005):
        exp = SpaceArmExperiment(controller='adaptive', monitor=True, dt=dt, **SHORT)
        _, record, log = _run(exp)
        V, dV = record.V, np.diff(record.V)
        assert not np.any(log.saturated)
        assert np.all(np.isfinite(V)) and V[-1] < V[0]
        assert dV[dV > 0].sum() < 1e-2 * (V[0] - V[-1])
        rises[dt] = dV.max()
    assert 3.0 < rises[0.01] / rises[0.005] < 5.0, rises
    assert rises[0.005] < 1e-5 * V.max()
    # the computed-torque law is not passive w.r.t. its wrong model: V = 1/2 s^T M s grows
    _, record_ct, _ = _run(SpaceArmExperiment(controller='computed_torque', **SHORT))
    assert record_ct.V[-1] > record_ct.V[0] + 1e-9


def test_adaptive_beats_the_fixed_wrong_model_and_keeps_improving():
    """The adaptive law's first trial beats computed torque; later trials improve further."""
    base = dict(SHORT, monitor=False)
    _, _, log_ct = _run(SpaceArmExperiment(controller='computed_torque', **base))
    setup = make_setup(SpaceArmExperiment(controller='adaptive', **base))
    errors = []
    for _ in range(3):
        _, log = run_trial(setup.plant, setup.controller, setup.reference)
        errors.append(_rms_arm(log, setup.reference))
    ct = _rms_arm(log_ct, setup.reference)
    assert errors[0] < 0.5 * ct
    assert errors[2] < errors[1] < errors[0]
    assert setup.controller.iteration == 4


def test_measured_base_option_tracks_like_the_reduced_form():
    """The O(n) formulation (base velocity measured) also learns and tracks."""
    base = dict(SHORT, monitor=False)
    _, _, log_ct = _run(SpaceArmExperiment(controller='computed_torque', **base))
    setup = make_setup(SpaceArmExperiment(controller='adaptive', formulation='measured_base',
                                          **base))
    for _ in range(2):
        record, log = run_trial(setup.plant, setup.controller, setup.reference)
    assert _rms_arm(log, setup.reference) < 0.5 * _rms_arm(log_ct, setup.reference)
    assert record.base_velocity.shape == (setup.reference.n_samples, 3)
    assert np.abs(record.base_velocity).max() > 1e-4    # the base does translate


def test_runaway_adaptation_stops_the_trial_and_keeps_the_memory():
    """Estimates beyond the bound raise AdaptationRunaway; the memory stays what it was."""
    exp = SpaceArmExperiment(controller='adaptive', monitor=False, **SHORT,
                             adaptive_gains=AdaptiveGains.create(gamma=(1e13, 1e13, 1e13, 1e13)))
    setup = make_setup(exp)
    ctl, plant, ref = setup.controller, setup.plant, setup.reference
    before = ctl.theta.copy()
    plant.reset(ref.q[0, 3:], ref.dq[0, 3:])
    ctl.begin_trial()
    with pytest.raises(AdaptationRunaway, match='group scales from its nominal'):
        for k in range(ref.n_samples):
            plant.step(ctl.command(k, *plant.measurement()))
    stopped_at = ctl.next_sample
    ctl.abort_trial()
    assert 0 < stopped_at < ref.n_samples
    np.testing.assert_array_equal(ctl.theta, before)
    assert ctl.iteration == 1 and not ctl.in_trial


def _controller(n_links=3, **kw):
    params = SpaceArmParams.default(n_links)
    model = SpaceArmControlModel(params)
    ref = sample_reference(n_links, t_f=0.05, dt=0.005, delta=(1e-4,))
    theta = parameters_of(params.nominal(), model.layout)
    return SpaceArmAdaptiveController(ref, model, AdaptiveGains.create(n_links=n_links), theta,
                                      **kw), SpaceArmPlant(params, 0.005), ref


def test_protocol_order_gaps_and_completeness():
    """Samples in order; gaps only when allowed, counted, and never learned from."""
    ctl, plant, ref = _controller()
    plant.reset(ref.q[0, 3:])
    with pytest.raises(IlcValueError, match='no trial is running'):
        ctl.command(0, *plant.measurement())
    ctl.begin_trial()
    ctl.command(0, *plant.measurement())
    with pytest.raises(IlcValueError, match='out of order'):
        ctl.command(0, *plant.measurement())
    with pytest.raises(IlcValueError, match='out of order'):
        ctl.command(3, *plant.measurement())
    ctl.command(3, *plant.measurement(), allow_gap=True)
    assert ctl.missing_samples == 2 and ctl.next_sample == 4
    for k in range(4, ref.n_samples):
        ctl.command(k, *plant.measurement())
    assert ctl.trial_ended and not ctl.trial_complete
    with pytest.raises(IlcValueError, match='incomplete'):
        ctl.close_trial()
    ctl.abort_trial()
    gains = AdaptiveGains.create(Lambda=3.0)
    ctl.begin_trial()
    ctl.set_gains(gains)
    assert ctl.gains_pending and ctl.gains.Lambda[0] == 2.0
    ctl.abort_trial()
    ctl.begin_trial()
    assert not ctl.gains_pending and ctl.gains.Lambda[0] == 3.0


def test_bad_measurements_rejected_and_nothing_stored():
    """NaN, wrong lengths, a non-unit quaternion: refused with a reason, state unchanged."""
    ctl, plant, ref = _controller()
    plant.reset(ref.q[0, 3:])
    ctl.begin_trial()
    q, dq = plant.measurement()
    bad_q = q.copy()
    bad_q[1] = np.nan
    with pytest.raises(IlcValueError, match='NaN'):
        ctl.command(0, bad_q, dq)
    with pytest.raises(IlcDimensionError, match='measurement must have shapes'):
        ctl.command(0, q[:-1], dq)
    long_quat = q.copy()
    long_quat[-1] = 2.0
    with pytest.raises(IlcValueError, match='unit length'):
        ctl.command(0, long_quat, dq)
    assert ctl.next_sample == 0
    ctl.command(0, q, dq)
    measured = SpaceArmAdaptiveController(ref, SpaceArmControlModel(ctl.model.params,
                                                                    'measured_base'),
                                          ctl.gains, np.zeros(10 * 4))
    measured.begin_trial()
    with pytest.raises(IlcValueError, match='base_velocity'):
        measured.command(0, q, dq)


def test_bad_gains_rejected_with_the_value():
    """Gains are validated at construction, naming the gain."""
    with pytest.raises(IlcConfigError, match='KD must be > 0'):
        AdaptiveGains.create(KD=[400, 400, 400, 300, -1, 100])
    with pytest.raises(IlcConfigError, match='Lambda must have 6'):
        AdaptiveGains.create(Lambda=[1.0, 2.0])
    with pytest.raises(IlcConfigError, match='gamma must be >= 0'):
        AdaptiveGains.create(gamma=(1.0, -1.0, 1.0, 1.0))
    with pytest.raises(IlcConfigError, match='estimate_limit'):
        AdaptiveGains.create(estimate_limit=float('nan'))


def test_wheel_torques_put_the_commanded_force_on_the_attitude():
    """-E^T A tau_w equals the commanded attitude force; the plant feels exactly that."""
    model = SpaceArmControlModel(SpaceArmParams.default(3))
    rng = np.random.default_rng(0)
    for _ in range(5):
        y = rng.uniform(-1, 1, 6)
        force = rng.normal(size=3)
        np.testing.assert_allclose(model.attitude_force(y, model.wheel_torques(y, force)),
                                   force, atol=1e-12)


def test_ilc_is_the_kuc_law_itself():
    """The ilc controller runs JointLearningController (reused) and learns by its rule."""
    exp = SpaceArmExperiment(controller='ilc', **SHORT)
    setup = make_setup(exp)
    ctl = setup.controller
    assert type(ctl.law) is JointLearningController
    record, log = run_trial(setup.plant, ctl, setup.reference)
    g = default_ilc_gains(3)
    np.testing.assert_array_equal(ctl.H, kuc_update(record.H, record.Te, g.beta, g.shift))
    # the effort the plant got is the Kuc command T mapped: arm directly, attitude via wheels
    k = 10
    y = np.concatenate(([0.0], [0.0], [0.0], log.arm_q[k]))
    np.testing.assert_allclose(log.applied[k, :3], record.T[k, 3:], atol=1e-12)
    assert ctl.iteration == 2
    assert np.all(np.isfinite(y))


def test_monitor_needs_no_gain_for_fixed_groups():
    """With every gain zero V is the kinetic part only (1/2 s^T M s), never NaN."""
    params = SpaceArmParams.default(3)
    model = SpaceArmControlModel(params)
    theta = parameters_of(params, model.layout)
    mon = LyapunovMonitor(model, theta, np.zeros(theta.size))
    s = np.ones(6)
    y = np.zeros(6)
    assert mon(y, s, theta + 1.0) == pytest.approx(0.5 * s @ model.mass_matrix(y, theta) @ s)


def test_lyapunov_value_available_per_sample():
    """With a monitor, V of the last commanded sample is there for the node to publish."""
    params = SpaceArmParams.default(3)
    model = SpaceArmControlModel(params)
    ref = sample_reference(3, t_f=0.05, dt=0.005, delta=(1e-4,))
    theta_true = parameters_of(params, model.layout)
    gains = AdaptiveGains.create()
    mon = LyapunovMonitor(model, theta_true, gains.gamma_vector(model.layout))
    ctl = SpaceArmAdaptiveController(ref, model, gains, parameters_of(params.nominal(),
                                                                      model.layout), monitor=mon)
    plant = SpaceArmPlant(params, 0.005)
    plant.reset(ref.q[0, 3:])
    assert ctl.last_lyapunov is None
    ctl.begin_trial()
    plant.step(ctl.command(0, *plant.measurement()))
    tilde = ctl.theta - theta_true
    assert ctl.last_lyapunov == pytest.approx(0.5 * tilde @ (tilde / gains.gamma_vector(
        model.layout)))        # s = 0 at the first sample


def test_default_kd_keeps_the_sampled_loop_stable_for_long_arms():
    """sized_arm_kd: n = 3 keeps the pattern; n = 6, 12 lower it to lambda_max(M^-1 K_D) dt <= 1.

    The rate predicts what a trial does: at n = 6 the plain pattern (rate 25) runs the
    adaptation away within one trial, the sized gains track.
    """
    from ilc_ros.systems.spacearm.core.controllers import (default_arm_kd, KD_RATE_LIMIT,
                                                           sized_arm_kd)
    from ilc_ros.systems.spacearm.core.convergence import sampled_rate
    assert sized_arm_kd(3) == default_arm_kd(3)
    for n in (3, 6, 12):
        nominal = SpaceArmParams.default(n).nominal()
        model = SpaceArmControlModel(nominal, 'reduced')
        theta = parameters_of(nominal, model.layout)
        ref = sample_reference(n)
        sized = sampled_rate(model, theta, ref, (400.0,) * 3 + sized_arm_kd(n), stride=50)
        plain = sampled_rate(model, theta, ref, (400.0,) * 3 + default_arm_kd(n), stride=50)
        assert sized <= KD_RATE_LIMIT + 0.05, (n, sized)     # stride 50 sees more samples
        if n > 3:
            assert plain > 20 and np.all(np.array(sized_arm_kd(n)) <= default_arm_kd(n))
    assert AdaptiveGains.create(n_links=6).KD[3:].tolist() == list(sized_arm_kd(6))
    setup, _, log = _run(SpaceArmExperiment(n_links=6))
    assert _rms_arm(log, setup.reference) < 3e-3
    plain_gains = AdaptiveGains.create(KD=(400.0,) * 3 + default_arm_kd(6), n_links=6)
    with pytest.raises(AdaptationRunaway):
        _run(SpaceArmExperiment(n_links=6, adaptive_gains=plain_gains))


def test_the_session_reports_the_sampled_rate_for_both_formulations():
    """What the controller node warns about: the same rate for reduced and measured_base."""
    from ilc_ros.systems import get
    from ilc_ros.systems.spacearm.core.controllers import default_arm_kd
    from ilc_ros.systems.spacearm.core.session import ControllerSession
    system = get('spacearm')
    rates = []
    for formulation in ('reduced', 'measured_base'):
        values = system.settings({'spacearm_controller': {
            'n_links': 6, 'KD_arm': list(default_arm_kd(6)), 'K': [100.0], 'L': [30.0],
            'beta': [0.6], 'formulation': formulation}})['spacearm_controller']
        rates.append(ControllerSession(values).sampled_rate(sample_reference(6)))
    assert rates[0] == pytest.approx(rates[1], rel=1e-12) and rates[0] > 20
    values = system.settings({'spacearm_controller': {'controller': 'ilc'}})
    assert ControllerSession(values['spacearm_controller']).sampled_rate(sample_reference()) \
        is None


def test_leakage_pulls_the_estimates_toward_nominal_by_dt_sigma():
    """At sample 0 the arm is on the reference (s = 0): only the leak moves the estimates.

    The step is exactly -dt sigma (theta_hat - theta_0), and the plain law (sigma = 0) leaves them
    as they were. The gain is checked like every gain: negative, NaN or a bool is refused.
    """
    params = SpaceArmParams.default(3)
    model = SpaceArmControlModel(params)
    ref = sample_reference(3, t_f=0.05, dt=0.005, delta=(1e-4,))
    nominal = parameters_of(params.nominal(), model.layout)
    start = nominal * 1.3 + 0.01
    updates = []
    for sigma in (0.0, 2.0):
        gains = AdaptiveGains.create(n_links=3, leakage=sigma)
        ctl = SpaceArmAdaptiveController(ref, model, gains, nominal, theta=start)
        plant = SpaceArmPlant(params, 0.005)
        plant.reset(ref.q[0, 3:])
        ctl.begin_trial()
        ctl.command(0, *plant.measurement())
        updates.append(ctl.theta_hat.copy())
    np.testing.assert_allclose(updates[1] - updates[0], -0.005 * 2.0 * (start - nominal),
                               rtol=1e-9, atol=1e-15)
    np.testing.assert_array_equal(updates[0], start)
    for bad in (-1.0, float('nan'), True):
        with pytest.raises(IlcConfigError, match='leakage'):
            AdaptiveGains.create(n_links=3, leakage=bad)
