"""Tests of ilc_ros.params (spec tables, check_value) and config/puma560_kuc.yaml."""

import math
from pathlib import Path

import pytest
import yaml

from ilc_ros.params import (check_bounds_text, check_value, CONTROLLER_PARAMS, PLANT_PARAMS,
                            RECORDER_PARAMS, spec_table)

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / 'config' / 'puma560_kuc.yaml'
TABLES = {'plant_sim': PLANT_PARAMS, 'ilc_controller': CONTROLLER_PARAMS,
          'trial_recorder': RECORDER_PARAMS}
ALL_SPECS = [s for table in TABLES.values() for s in table]
PLANT, CTRL, REC = (spec_table(t) for t in (PLANT_PARAMS, CONTROLLER_PARAMS, RECORDER_PARAMS))


@pytest.fixture(scope='module')
def config():
    """Parse the YAML parameter file."""
    with open(CONFIG) as f:
        return yaml.safe_load(f)


def test_names_unique_per_table():
    """No table declares a name twice."""
    for table in TABLES.values():
        names = [s.name for s in table]
        assert len(names) == len(set(names)), names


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


def test_bounds_text():
    """The descriptor text shows open and closed ends."""
    assert check_bounds_text(PLANT['dt']) == 'in (0.0, 1.0]'
    assert check_bounds_text(PLANT['disturbance_frequency']) == 'in [0.0, inf)'


def test_descriptors_build():
    """Every spec yields an rclpy ParameterDescriptor with its range (rcl_interfaces only)."""
    pytest.importorskip('rcl_interfaces.msg')
    from ilc_ros.params import descriptor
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


# ----------------------------------------------------------------------------- YAML


def test_yaml_nodes_and_keys_are_declared(config):
    """Each node's ros__parameters keys are its declared specs (plus use_sim_time), all of them."""
    assert set(config) == set(TABLES)
    for node, table in TABLES.items():
        params = config[node]['ros__parameters']
        declared = {s.name for s in table}
        assert set(params) - {'use_sim_time'} <= declared, (node, set(params) - declared)
        assert declared <= set(params), (node, declared - set(params))


def _ros_type(value):
    if isinstance(value, list):
        return ('list', _ros_type(value[0]) if value else None)
    return type(value)


def test_yaml_values_are_valid_and_of_the_declared_type(config):
    """Each YAML value passes check_value and has the default's type (rclpy types are static)."""
    for node, table in TABLES.items():
        params, specs = config[node]['ros__parameters'], spec_table(table)
        for name, value in params.items():
            if name == 'use_sim_time':
                assert value is True
                continue
            spec = specs[name]
            assert check_value(spec, value) is None, (node, name, value)
            assert _ros_type(value) == _ros_type(spec.default), (node, name, value, spec.default)


def test_yaml_holds_the_paper_settings(config):
    """K 100,200,100; L 30,70,30; beta 0.6; dt 5 ms; t_f 6 s; 5 kg from trial 51; limits."""
    plant = config['plant_sim']['ros__parameters']
    ctrl = config['ilc_controller']['ros__parameters']
    assert ctrl['K'] == [100.0, 200.0, 100.0]
    assert ctrl['L'] == [30.0, 70.0, 30.0]
    assert ctrl['beta'] == [0.6, 0.6, 0.6]
    assert plant['dt'] == 0.005 and plant['t_f'] == 6.0
    assert plant['payload_mass'] == 5.0 and plant['payload_first_trial'] == 51
    assert plant['torque_limits'] == [97.6, 186.4, 89.4]
    assert plant['trajectory'] == 'kuc1991' and plant['substeps'] == 1
    assert plant['joint_names'] == ctrl['joint_names'] == ['joint1', 'joint2', 'joint3']
    assert all(not any(plant[f'disturbance_{k}']) for k in ('amplitude', 'offset'))


def test_yaml_agrees_with_the_spec_defaults(config):
    """The file and the defaults describe the same (paper) experiment."""
    for node, table in TABLES.items():
        params = config[node]['ros__parameters']
        for spec in table:
            assert params[spec.name] == spec.default, (node, spec.name)
