"""Tests of the parameter tables' one check (check_value) and their ROS descriptors.

The examples use the kuc1991 tables; that every system's YAML equals its tables is checked by
test/test_registry.py for every registered system.
"""

import math

import pytest

from ilc_ros.core.params import check_value, RECORDER_PARAMS, spec_table
from ilc_ros.systems import all_systems
from ilc_ros.systems.kuc1991.params import CONTROLLER_PARAMS, PLANT_PARAMS

TABLES = {'kuc1991_plant': PLANT_PARAMS, 'kuc1991_controller': CONTROLLER_PARAMS,
          'trial_recorder': RECORDER_PARAMS}
ALL_SPECS = [s for system in all_systems() for node in system.nodes for s in node.table] \
    + list(RECORDER_PARAMS)
PLANT, CTRL, REC = (spec_table(t) for t in (PLANT_PARAMS, CONTROLLER_PARAMS, RECORDER_PARAMS))


def test_names_unique_per_table():
    """No table of any system declares a name twice."""
    for system in all_systems():
        for node in system.nodes:
            names = [s.name for s in node.table]
            assert len(names) == len(set(names)), (node.executable, names)


@pytest.mark.parametrize('spec', ALL_SPECS, ids=[s.name for s in ALL_SPECS])
def test_every_default_passes_its_check(spec):
    """Each default is valid for its own spec and has a description."""
    assert check_value(spec, spec.default) is None
    assert spec.description.strip()
    if spec.choices is not None:
        assert spec.default in spec.choices


@pytest.mark.parametrize('table, name, value, words', [
    (CTRL, 'beta', [0.6, 2.5, 0.6], ['beta', '(0.0, 2.0)']),
    (CTRL, 'beta', [0.0, 0.6, 0.6], ['beta', '(0.0, 2.0)']),
    (CTRL, 'beta', [0.6, 0.6, 2.0], ['beta', '(0.0, 2.0)']),
    (CTRL, 'K', [100.0, -200.0, 100.0], ['K', 'positive']),
    (CTRL, 'K', [100.0, 0.0, 100.0], ['K', 'positive']),
    (CTRL, 'K', [100.0, 200.0], ['K', '3 values']),
    (CTRL, 'K', [100.0, 200.0, 100.0, 1.0], ['K', '3 values']),
    (CTRL, 'K', [100.0, math.nan, 100.0], ['K', 'finite']),
    (CTRL, 'K', 100.0, ['K', 'list']),
    (CTRL, 'K', 'abc', ['K', 'list', "'abc'"]),
    (CTRL, 'L', [30.0, 70.0, -30.0], ['L', 'positive']),
    (CTRL, 'L', [30.0, math.inf, 30.0], ['L', 'finite']),
    (CTRL, 'shift', -1, ['shift', '>= 0']),
    (CTRL, 'shift', 101, ['shift', '<= 100']),
    (CTRL, 'memory_mode', 'sometimes', ['memory_mode', 'auto']),
    (CTRL, 'memory_keep_trials', -1, ['memory_keep_trials']),
    (CTRL, 'pending_timeout', 0.0, ['pending_timeout', '> 0.0']),
    (PLANT, 'dt', 0.0, ['dt', '> 0.0']),
    (PLANT, 'dt', -1.0, ['dt', '> 0.0']),
    (PLANT, 'dt', 2.0, ['dt', '<= 1.0']),
    (PLANT, 'dt', math.nan, ['dt', 'finite']),
    (PLANT, 't_f', math.nan, ['t_f', 'finite']),
    (PLANT, 't_f', math.inf, ['t_f', 'finite']),
    (PLANT, 't_f', 0.0, ['t_f', '> 0.0']),
    (PLANT, 'mode', 'fast', ['mode', 'lockstep', 'realtime']),
    (PLANT, 'trajectory', 'figure8', ['trajectory', 'kuc1991']),
    (PLANT, 'substeps', 0, ['substeps', '>= 1']),
    (PLANT, 'payload_mass', -5.0, ['payload_mass', '>= 0.0']),
    (PLANT, 'payload_mass', 101.0, ['payload_mass', '<= 100.0']),
    (PLANT, 'payload_first_trial', -1, ['payload_first_trial']),
    (PLANT, 'torque_limits', [97.6, 0.0, 89.4], ['torque_limits', 'positive']),
    (PLANT, 'torque_limits', [97.6, 186.4], ['torque_limits', '3 values']),
    (PLANT, 'disturbance_frequency', [0.0, -1.0, 0.0], ['disturbance_frequency', '>= 0.0']),
    (PLANT, 'disturbance_amplitude', [0.0, 0.0], ['disturbance_amplitude', '3 values']),
    (PLANT, 'disturbance_offset', [0.0, math.nan, 0.0], ['disturbance_offset', 'finite']),
    (PLANT, 'command_timeout', -2.0, ['command_timeout']),
    (PLANT, 'startup_timeout', 4000.0, ['startup_timeout', '<= 3600.0']),
    (REC, 'chunk_size', 100, ['chunk_size', '>= 1024']),
])
def test_bad_values_give_a_reason_naming_the_parameter(table, name, value, words):
    """check_value returns a reason starting with the name and stating the rule."""
    reason = check_value(table[name], value)
    assert reason is not None, (name, value)
    assert reason.startswith(name + ' ')
    for word in words:
        assert word in reason, (reason, word)


@pytest.mark.parametrize('table, name, value', [
    (CTRL, 'beta', [1e-9, 1.999, 1.0]), (CTRL, 'K', [1e-3, 1e6, 1]), (CTRL, 'shift', 0),
    (CTRL, 'shift', 100), (PLANT, 'dt', 1.0), (PLANT, 'dt', 1e-6), (PLANT, 't_f', 6),
    (PLANT, 'mode', 'realtime'), (PLANT, 'payload_mass', 0.0), (PLANT, 'startup_timeout', 0.0),
    (PLANT, 'disturbance_offset', [-5.0, 0.0, 5.0]), (CTRL, 'memory_mode', 'new'),
    (CTRL, 'beta', (0.6, 0.6, 0.6)),
])
def test_good_values_pass(table, name, value):
    """Values inside the bounds (including closed ends) are accepted."""
    assert check_value(table[name], value) is None


def test_constraint_text():
    """The descriptor text shows open and closed ends, array rules and read-only rows."""
    from ilc_ros.ros.parameters import constraint_text
    assert constraint_text(PLANT['dt']) == 'in (0.0, 1.0]'
    assert constraint_text(PLANT['disturbance_frequency']) == \
        'exactly 3 values; every element >= 0.0'
    assert constraint_text(CTRL['beta']) == 'exactly 3 values; every element in (0.0, 2.0)'
    assert constraint_text(CTRL['K']) == 'exactly 3 values; every element > 0'
    assert constraint_text(PLANT['mode']) == "one of ['lockstep', 'realtime']"
    assert 'read-only' in constraint_text(PLANT['torque_limits'])


def test_descriptors_build():
    """Every spec yields an rclpy ParameterDescriptor with its range (rcl_interfaces only)."""
    pytest.importorskip('rcl_interfaces.msg')
    from ilc_ros.ros.parameters import descriptor
    for spec in ALL_SPECS:
        d = descriptor(spec)
        assert d.read_only == spec.read_only
        assert d.description.startswith(spec.description)
    sub = descriptor(PLANT['substeps'])
    assert (sub.integer_range[0].from_value, sub.integer_range[0].to_value) == (1, 10000)
    mass = descriptor(PLANT['payload_mass'])
    assert (mass.floating_point_range[0].from_value,
            mass.floating_point_range[0].to_value) == (0.0, 100.0)
    assert descriptor(PLANT['dt']).additional_constraints == 'in (0.0, 1.0]'
    dt = descriptor(PLANT['dt']).floating_point_range[0]
    assert (dt.from_value, dt.to_value) == (0.0, 1.0)
    assert descriptor(CTRL['beta']).additional_constraints.startswith('exactly 3 values')
