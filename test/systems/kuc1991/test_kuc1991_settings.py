"""One source of truth: the core's defaults are the parameter tables' (the paper's settings)."""

import numpy as np

from ilc_ros.core.models.puma560 import JOINT_NAMES, PUMA560_KUC
from ilc_ros.systems.kuc1991 import SYSTEM
from ilc_ros.systems.kuc1991.core.batch import KucExperiment


def test_batch_defaults_are_the_tables_defaults():
    """KucExperiment() is the experiment the nodes run with the tables' defaults."""
    core, table = KucExperiment(), KucExperiment.from_settings(SYSTEM.settings())
    for name in ('trajectory', 't_f', 'dt', 'substeps', 'payload', 'n_iterations', 'learning'):
        assert getattr(core, name) == getattr(table, name), name
    for name in ('K', 'L', 'beta', 'shift'):
        np.testing.assert_array_equal(getattr(core.gains, name), getattr(table.gains, name))
    assert core.disturbance is None and table.disturbance is None


def test_model_constants_are_the_tables_defaults():
    """The torque limits and joint names of the plant table are the model's."""
    plant = SYSTEM.defaults()['kuc1991_plant']
    assert tuple(plant['torque_limits']) == PUMA560_KUC.torque_limits
    assert tuple(plant['joint_names']) == JOINT_NAMES


def test_settings_check_every_override():
    """An override is checked by the same rule as a ROS parameter set."""
    import pytest
    from ilc_ros.core.errors import IlcConfigError
    with pytest.raises(IlcConfigError, match='beta must lie in'):
        SYSTEM.settings({'controller': {'beta': [0.6, 2.5, 0.6]}})
    with pytest.raises(IlcConfigError, match="no parameter 'gain'"):
        SYSTEM.settings({'controller': {'gain': 1.0}})
    s = SYSTEM.settings({'plant': {'n_trials': 3}, 'kuc1991_controller': {'shift': 0}})
    assert s['kuc1991_plant']['n_trials'] == 3 and s['kuc1991_controller']['shift'] == 0
