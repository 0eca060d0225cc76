"""The parameter tables: one source of truth with the core, and reasons for bad values."""

import numpy as np
import pytest

from ilc_ros.core.errors import IlcConfigError
from ilc_ros.core.params import ParamSpec, ParamTable
from ilc_ros.systems.spacearm.core import settings
from ilc_ros.systems.spacearm.core.batch import SpaceArmExperiment
from ilc_ros.systems.spacearm.core.model import SpaceArmParams


def test_tables_are_param_spec_rows_with_unique_names():
    """Both tables are ParamTables of ParamSpec rows; names are unique; defaults pass."""
    for table in (settings.PLANT_PARAMS, settings.CONTROLLER_PARAMS):
        assert isinstance(table, ParamTable)
        assert all(isinstance(s, ParamSpec) for s in table)
        names = [s.name for s in table]
        assert len(names) == len(set(names))
        assert table.check(table.defaults()) is None
    assert settings.CONTROLLER_PARAMS.cross_check is settings.per_joint_lengths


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
    ctrl, plant = settings.CONTROLLER_PARAMS, settings.PLANT_PARAMS
    assert ctrl.check({'gamma': [1.0, -1.0, 0, 0]}).startswith('gamma must be >= 0.0')
    assert ctrl.check({'controller': 'pid'}).startswith(
        "controller must be one of ['adaptive', 'computed_torque', 'ilc']")
    assert ctrl.check({'Lambda': 0.0}).startswith('Lambda must be > 0.0')
    assert 'n_links' in plant.check({'n_links': 0})
    # The lengths follow n_links (the table's check across rows, on the defaults updated).
    assert ctrl.check({'n_links': 5, 'KD_arm': [1.0, 2.0]}) == \
        'KD_arm must have 1 or 5 values (one per arm joint for n_links = 5); got 2'
    assert ctrl.check({'n_links': 5, 'KD_arm': [100.0]}) == \
        'K must have 1 or 8 values (one per channel for n_links = 5); got 6'
    assert ctrl.check({'n_links': 5, 'KD_arm': [100.0], 'K': [1.0] * 8, 'L': [1.0],
                       'beta': [0.5]}) is None
    assert ctrl.check({'beta': [0.5, 0.5]}) == \
        'beta must have 1 or 6 values (one per channel for n_links = 3); got 2'
    assert plant.check({'n_links': 5, 'arm_start': [0.1, 0.2]}) is None      # cycled


def test_the_batch_path_refuses_what_the_node_refuses():
    """SystemSpec.settings runs the controller table's length check: the reason names it."""
    from ilc_ros.systems import get
    system = get('spacearm')
    with pytest.raises(IlcConfigError, match=r'spacearm_controller: L must have 1 or 11 '
                                             r'values \(one per channel for n_links = 8\)'):
        system.settings({'controller': {'n_links': 8, 'KD_arm': [50.0], 'K': [100.0]}})
    s = system.settings({'controller': {'n_links': 8, 'KD_arm': [50.0], 'K': [100.0],
                                        'L': [30.0], 'beta': [0.5]}})
    assert s['spacearm_controller']['n_links'] == 8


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


def test_batch_does_not_import_the_tables():
    """The tables import batch (its defaults); batch never imports them, even lazily."""
    import ast
    from ilc_ros.systems.spacearm.core import batch
    with open(batch.__file__, encoding='utf-8') as f:
        tree = ast.parse(f.read())
    imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)} | {
        a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    assert 'ilc_ros.systems.spacearm.core' in imported          # the probe sees imports
    assert not any(m and m.endswith('settings') for m in imported), imported
    assert not any(a.name == 'settings' for n in ast.walk(tree)
                   if isinstance(n, ast.ImportFrom) for a in n.names)
