"""kuc1991 with the selectable laws, in-process: settings, the law's model, the batch runs."""

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from ilc_ros.core.errors import IlcConfigError
from ilc_ros.core.joint_space.gains import JointGains
from ilc_ros.core.joint_space.laws import LawSettings, scaled_model
from ilc_ros.core.models.puma560 import build_model, LinkInertia, PUMA560_KUC
from ilc_ros.systems.kuc1991 import SYSTEM
from ilc_ros.systems.kuc1991.core.batch import KucExperiment, PAPER_LAW, run, run_batch


def settings(t_f=1.0, payload_first_trial=0, **ctrl):
    return SYSTEM.settings({'plant': {'t_f': t_f, 'payload_first_trial': payload_first_trial},
                            'controller': ctrl})


def ratios(results, k):
    e = np.array([r['rms_e'] for r in results])
    de = np.array([r['rms_de'] for r in results])
    return e[k - 1] / e[0], de[k - 1] / de[0]


def test_law_settings_defaults_are_the_tables():
    """PAPER_LAW is what the tables' defaults build; bad values are refused by name."""
    assert PAPER_LAW == KucExperiment.from_settings(SYSTEM.settings()).law
    assert KucExperiment().law == PAPER_LAW
    # Empty vectors derive from the gains exactly as the table's defaults were chosen.
    assert LawSettings().resolved(KucExperiment().gains) == PAPER_LAW
    with pytest.raises(IlcConfigError, match='law must be one of'):
        SYSTEM.settings({'controller': {'law': 'p_type'}})
    with pytest.raises(IlcConfigError, match='model_error must be >= -0.5'):
        LawSettings.from_params({'model_error': -0.9})
    with pytest.raises(IlcConfigError, match='noilc_r must be positive'):
        LawSettings.from_params({'noilc_r': [0.01, 0.0, 0.01]})
    with pytest.raises(IlcConfigError, match='pdq_kp must have 3 values'):
        LawSettings.from_params({'pdq_kp': [1.0, 2.0]})


def test_model_error_scales_every_inertial_parameter():
    """With model_error 0.2, D, B and G of the law's model are 1.2 times the plant's.

    Checked against the arm built from Table I's numbers scaled by hand, and by RNEA.
    """
    s = 1.2
    links = tuple(LinkInertia(k.mass * s, k.com, tuple(i * s for i in k.inertia_diag))
                  for k in PUMA560_KUC.links)
    by_hand = build_model(0.0, dataclasses.replace(
        PUMA560_KUC, links=links,
        armature=tuple(a * s for a in PUMA560_KUC.armature)))
    plant, law = build_model(0.0), scaled_model(build_model(0.0), 0.2)
    for a, b in zip(by_hand.inertias, law.inertias):
        np.testing.assert_allclose(a.toDynamicParameters(), b.toDynamicParameters(),
                                   rtol=1e-14, atol=1e-15)
    np.testing.assert_array_equal(by_hand.armature, law.armature)
    rng = np.random.default_rng(0)
    for _ in range(5):
        q, v, a = rng.uniform(-1, 1, 3), rng.uniform(-2, 2, 3), rng.uniform(-3, 3, 3)
        np.testing.assert_allclose(pin.rnea(law, law.createData(), q, v, a),
                                   1.2 * pin.rnea(plant, plant.createData(), q, v, a),
                                   rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(scaled_model(plant, 0.0).armature, plant.armature)
    np.testing.assert_array_equal(build_model(0.0).inertias[2].mass, plant.inertias[2].mass)


def test_kuc_law_is_unchanged():
    """The kuc law runs the paper's update exactly as before (no law object)."""
    exp = KucExperiment(t_f=1.0, n_iterations=3, payload=KucExperiment().payload.__class__())
    a = run_batch(exp)
    b = run(settings(), iterations=3)
    for x, y in zip(a, b):
        for name in ('rms_e', 'rms_de', 'sum_H2'):
            np.testing.assert_array_equal(x[name], y[name])
    assert LawSettings().build(exp.reference(), exp.gains, build_model(0.0)) is None


@pytest.mark.parametrize('model_error', [0.0, 0.2])
def test_norm_optimal_reaches_one_percent_within_a_handful(model_error):
    """The full 6 s trial: below 1 % of trial 1 in position and velocity by trial 4.

    Measured: trial 3 with the exact model, trial 4 with 20 % heavier; the paper's law needs
    34. The law's predicted cost of the next trial is close to what that trial measures.
    """
    res = run(settings(t_f=6.0, law='norm_optimal', model_error=model_error), iterations=4)
    e, de = ratios(res, 4)
    assert np.all(e < 0.01) and np.all(de < 0.01), (e, de)
    predicted, measured = res[0]['noilc_predicted_cost'], res[1]['noilc_cost']
    assert measured < (0.01 if model_error == 0.0 else 0.05) * res[0]['noilc_cost']
    if model_error == 0.0:
        assert predicted < measured < 100 * predicted
        e3, de3 = ratios(res, 3)
        assert np.all(e3 < 0.01) and np.all(de3 < 0.01)


def test_norm_optimal_wrong_sign_model_diverges():
    """A control: the update with the model's sign flipped makes the error grow."""
    exp = KucExperiment.from_settings(settings(law='norm_optimal'), 3)
    law = exp.law.build(exp.reference(), exp.gains, build_model(0.0))
    solver = law.solver
    solver._G = -solver._G                       # the feedforward term with the wrong sign
    from ilc_ros.systems.kuc1991.core.batch import make_plant, run_trial
    from ilc_ros.core.joint_space.controller import JointLearningController
    ctrl = JointLearningController(exp.reference(), exp.gains, law=law)
    plant = make_plant(exp)
    first = run_trial(plant, ctrl)
    second = run_trial(plant, ctrl)
    assert np.sqrt(np.mean(second.e ** 2)) > np.sqrt(np.mean(first.e ** 2))


def test_pd_q_batch_applies_the_filtered_update():
    """The batch pd_q run: H of trial 2 is Q[H_1 + kp e_1(k+1) + kd de_1(k+1)] (H_1 = 0)."""
    from ilc_ros.core.ilc.q_filter import ZeroPhaseLowpass
    from ilc_ros.systems.kuc1991.core.batch import make_plant, run_trial
    from ilc_ros.core.joint_space.controller import JointLearningController
    exp = KucExperiment.from_settings(settings(law='pd_q', pdq_cutoff=8.0), 2)
    ctrl = JointLearningController(exp.reference(), exp.gains,
                                   law=exp.law.build(exp.reference(), exp.gains,
                                                     build_model(0.0)))
    rec = run_trial(make_plant(exp), ctrl)
    kp, kd = np.array(exp.law.pdq_kp), np.array(exp.law.pdq_kd)
    want = ZeroPhaseLowpass(8.0, 0.005)(kp * rec.e[1:] + kd * rec.de[1:])
    np.testing.assert_allclose(ctrl.H[:-1], want, rtol=0, atol=1e-12)
    res = run(settings(t_f=6.0, law='pd_q'), iterations=5)
    e, de = ratios(res, 5)
    assert np.all(e < 0.1) and np.all(de < 0.15)       # about as fast as the paper's law


def test_law_changes_with_gains_of_the_record():
    """The norm-optimal model is the closed loop of the gains it is built for."""
    exp = KucExperiment.from_settings(settings(law='norm_optimal', t_f=0.2), 1)
    ref = exp.reference()
    stiff = dataclasses.replace(exp.gains, K=exp.gains.K * 2)
    model = build_model(0.0)
    a = exp.law.linear_model(ref, exp.gains, model)
    b = exp.law.linear_model(ref, JointGains.create(stiff.K, stiff.L, stiff.beta), model)
    assert np.abs(a.A - b.A).max() > 1e-3
    np.testing.assert_array_equal(a.B, b.B)
