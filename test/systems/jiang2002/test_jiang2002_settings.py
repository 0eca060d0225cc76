"""One source of truth: the core's defaults are the parameter tables' (the paper's settings)."""

import dataclasses

import numpy as np
import pytest

from ilc_ros.core.errors import IlcConfigError
from ilc_ros.core.scenes.cube import TRUE_POINTS
from ilc_ros.systems.jiang2002 import SYSTEM
from ilc_ros.systems.jiang2002.core.batch import VisualExperiment
from ilc_ros.systems.jiang2002.core.law import VisualIlcConfig


def test_law_defaults_are_the_tables_defaults():
    """VisualIlcConfig() equals the config the controller builds from the table's defaults."""
    table = VisualIlcConfig.from_params(SYSTEM.defaults()['jiang2002_controller'])
    assert dataclasses.asdict(VisualIlcConfig()) == dataclasses.asdict(table)


def test_batch_defaults_are_the_tables_defaults():
    """VisualExperiment() is the run the nodes make of the tables' defaults."""
    core, table = VisualExperiment(), VisualExperiment.from_settings(SYSTEM.settings())
    for f in dataclasses.fields(VisualExperiment):
        if f.name in ('config', 'camera'):
            continue
        assert getattr(core, f.name) == getattr(table, f.name), f.name
    assert core.camera == table.camera
    np.testing.assert_array_equal(np.reshape(
        SYSTEM.defaults()['jiang2002_plant']['points_t'], (3, 3)), TRUE_POINTS)


def test_ranges_are_the_tables():
    """The core refuses what the table refuses, with the table's reason."""
    with pytest.raises(IlcConfigError, match='Kd must be > 0.0'):
        VisualIlcConfig(Kd=0.0).validate()
    with pytest.raises(IlcConfigError, match='depth_leak must be <= 0.999'):
        VisualIlcConfig(depth_leak=1.0).validate()
    with pytest.raises(IlcConfigError, match='feedforward must be one of'):
        VisualIlcConfig(feedforward='sometimes').validate()
    with pytest.raises(IlcConfigError, match='positive real'):
        VisualIlcConfig(a=0.4).validate()        # in the table's range, refused by the kernel
