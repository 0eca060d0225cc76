"""The parameter tables: one source of truth with the core, and reasons for bad values."""

import numpy as np
import pytest

from ilc_ros.core.errors import IlcConfigError
from ilc_ros.core.params import ParamSpec
from ilc_ros.systems.spacearm.core import settings
from ilc_ros.systems.spacearm.core.batch import SpaceArmExperiment
from ilc_ros.systems.spacearm.core.model import SpaceArmParams


def test_tables_are_param_spec_rows_with_unique_names():
    """Both tables are ParamSpec rows; names are unique; defaults pass their own checks."""
    for table in (settings.PLANT_PARAMS, settings.CONTROLLER_PARAMS):
        assert all(isinstance(s, ParamSpec) for s in table)
        names = [s.name for s in table]
        assert len(names) == len(set(names))
        assert settings.validate(settings.defaults(table), table) == []


def test_table_defaults_are_the_core_defaults():
    """The experiment built from the tables' defaults is the core's default experiment."""
    built = settings.experiment_from_values()
    core = SpaceArmExperiment()
    for name in ('controller', 'formulation', 'n_links', 'trajectory', 't_f', 'dt', 'substeps',
                 'arm_start', 'arm_delta', 'payload_mass', 'n_iterations', 'learning',
                 'monitor'):
        assert getattr(built, name) == getattr(core, name), name
    assert built.params() == core.params() == SpaceArmParams.default(3)
    for name in ('Lambda', 'KD', 'gamma'):
        np.testing.assert_array_equal(getattr(built.gains(), name), getattr(core.gains(), name))
    assert built.gains().estimate_limit == core.gains().estimate_limit
    for name in ('K', 'L', 'beta'):
        np.testing.assert_array_equal(getattr(built.ilc_gains, name),
                                      getattr(SpaceArmExperiment(controller='ilc').gains(),
                                              name))


def test_bad_values_get_reasons_naming_them():
    """Range, choice and per-joint length errors are reported with the parameter's name."""
    reasons = settings.validate({'n_links': 5, 'KD_arm': [1.0, 2.0], 'gamma': [1.0, -1.0, 0, 0],
                                 'controller': 'pid', 'Lambda': 0.0},
                                settings.CONTROLLER_PARAMS)
    text = '\n'.join(reasons)
    assert 'KD_arm must have 1 or 5 values' in text
    assert 'gamma must be >= 0.0' in text
    assert "controller must be one of ['adaptive', 'computed_torque', 'ilc']" in text
    assert 'Lambda must be > 0.0' in text
    assert settings.validate({'n_links': 5, 'KD_arm': [100.0]}, settings.CONTROLLER_PARAMS) == []
    assert any('n_links' in r for r in settings.validate({'n_links': 0}, settings.PLANT_PARAMS))


def test_twelve_links_from_parameters():
    """Twelve links (and more) from parameters: per-joint lists of one value are broadcast."""
    exp = settings.experiment_from_values({'n_links': 12, 'n_trials': 1},
                                          {'KD_arm': [50.0], 'K': [100.0], 'L': [30.0],
                                           'beta': [0.5]})
    assert exp.n_links == 12 and exp.params().n_links == 12
    assert exp.gains().KD.shape == (15,) and np.all(exp.gains().KD[3:] == 50.0)
    assert exp.ilc_gains.K.shape == (15,)
    with pytest.raises(IlcConfigError, match='KD must have 15'):
        settings.experiment_from_values({'n_links': 12}, {'KD_arm': [1.0, 2.0]})
