"""Tests of the parameter tables' one check (check_value), their rows, tables and descriptors.

The examples use the kuc1991 tables and rows built here (every field for every type, the
refusal of a field that does not apply when the row is built, a table's check across rows in
the node); that every system's YAML equals its tables is checked by test/test_registry.py for
every registered system.
"""

import dataclasses
import math

import pytest

from ilc_ros.core.params import (check_value, check_values, coerce_value, cross_check_of,
                                 ParamSpec, ParamTable, RECORDER_PARAMS, spec_table)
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
    assert descriptor(PLANT['dt']).additional_constraints.startswith(
        'in (0.0, 1.0]; read-only while running: set at start-up (YAML or -p) (the trial grid')
    dt = descriptor(PLANT['dt']).floating_point_range[0]
    assert (dt.from_value, dt.to_value) == (0.0, 1.0)
    assert descriptor(CTRL['beta']).additional_constraints.startswith('exactly 3 values')


# ------------------------------------------------------------ every field for every type

def _row(default, **fields):
    return ParamSpec('p', default, 'A parameter.', **fields)


@pytest.mark.parametrize('default, fields, words', [
    # bool: no bounds, choices or list fields
    (True, {'low': 0}, ['low does not apply to a bool parameter']),
    (True, {'high': 1}, ['high does not apply']),
    (True, {'choices': (True, False)}, ['choices do not apply to a bool']),
    (True, {'length': 1}, ['length applies to lists only']),
    (True, {'positive_elements': True}, ['positive_elements applies to lists of numbers']),
    (True, {'element_open_range': (0.0, 1.0)}, ['element_open_range applies to lists of floats']),
    # str: choices only
    ('a', {'low': 0.0}, ['low does not apply to a str parameter']),
    ('a', {'high': 1.0}, ['high does not apply to a str parameter']),
    ('a', {'length': 1}, ['length applies to lists only']),
    ('a', {'positive_elements': True}, ['positive_elements']),
    ('a', {'element_open_range': (0.0, 1.0)}, ['element_open_range']),
    ('a', {'choices': ('a', 1)}, ['choices must match', 'str', '[1]']),
    ('a', {'choices': ()}, ['choices must be a non-empty tuple']),
    ('a', {'choices': ('b', 'c')}, ['default fails its own check', "p must be one of ['b', 'c']"]),
    # int: integer bounds, int choices, no list fields
    (3, {'low': 0.5}, ['low of an int parameter must be an integer']),
    (3, {'high': 9.0}, ['high of an int parameter must be an integer']),
    (3, {'choices': (3, 4.5)}, ['choices must match', 'int']),
    (3, {'choices': (True, 3)}, ['choices must match']),
    (3, {'length': 1}, ['length applies to lists only, not to an int parameter']),
    (3, {'positive_elements': True}, ['positive_elements', 'use low=0, open_low=True']),
    (3, {'element_open_range': (0.0, 9.0)}, ['element_open_range', 'use low and high']),
    (3, {'low': 5}, ['default fails its own check', 'p must be >= 5']),
    (3, {'low': 3, 'open_low': True}, ['default fails its own check', 'p must be > 3']),
    (3, {'high': 2}, ['default fails its own check', 'p must be <= 2']),
    # float: finite bounds, number choices, no list fields
    (1.0, {'low': math.nan}, ['low must be a finite number']),
    (1.0, {'high': True}, ['high must be a finite number']),
    (1.0, {'low': 2.0, 'high': 1.0}, ['low (2.0) must not exceed high (1.0)']),
    (1.0, {'open_low': True}, ['open_low needs low']),
    (1.0, {'choices': ('a',)}, ['choices must match', 'float']),
    (1.0, {'length': 1}, ['length applies to lists only, not to a float parameter']),
    (1.0, {'positive_elements': True}, ['positive_elements']),
    (1.0, {'element_open_range': (0.0, 2.0)}, ['element_open_range', 'use low and high']),
    (5.0, {'high': 2.0}, ['default fails its own check', 'p must be <= 2.0']),
    (math.inf, {}, ['default fails its own check', 'finite']),
    # lists: one element type; bounds and choices per element (numbers), open range floats only
    ([], {}, ['empty list default needs element_kind']),
    ([], {'element_kind': dict}, ['element_kind must be']),
    ([1.0], {'element_kind': float}, ['empty default only']),
    (1.0, {'element_kind': float}, ['empty default only']),
    ([1.0, 'a'], {}, ['one type']),
    ([1, 2.0], {}, ['one type']),
    ([None], {}, ['one type']),
    (['a'], {'low': 0}, ['low does not apply to a str list parameter']),
    (['a'], {'positive_elements': True}, ['positive_elements', 'a str list']),
    (['a'], {'choices': (1,)}, ['choices must match', 'str']),
    ([True], {'choices': (True,)}, ['choices do not apply to a bool list']),
    ([True], {'high': 1}, ['high does not apply to a bool list']),
    ([1, 2], {'element_open_range': (0.0, 3.0)}, ['lists of floats only, not to an int list']),
    ([1, 2], {'low': 0.5}, ['low of an int list parameter must be an integer']),
    ([1.0], {'length': 0}, ['length must be an integer >= 1']),
    ([1.0], {'length': True}, ['length must be an integer >= 1']),
    ([1.0], {'element_open_range': (2.0, 0.0)}, ['pair (lo, hi) with lo < hi']),
    ([1.0], {'element_open_range': [0.0, 2.0]}, ['pair (lo, hi)']),
    ([1.0], {'element_open_range': (0.0, math.inf)}, ['pair (lo, hi)']),
    ([1.0, 2.0], {'length': 3}, ['default fails its own check', 'p must have 3 values; got 2']),
    ([5.0], {'high': 2.0}, ['default fails its own check', 'p must be <= 2.0']),
    ([0.0], {'low': 0.0, 'open_low': True}, ['default fails its own check', 'p must be > 0.0']),
    ([0.5], {'choices': (1.0, 2.0)}, ['default fails its own check', 'only values of']),
    ([0, 1], {'positive_elements': True}, ['default fails its own check', 'positive']),
    ([2.0], {'element_open_range': (0.0, 2.0)}, ['default fails its own check', '(0.0, 2.0)']),
    # the row itself
    ({'a': 1}, {}, ['default must be a bool, int, float, str or a list']),
    (None, {}, ['default must be']),
])
def test_a_field_that_does_not_apply_is_refused_when_the_row_is_built(default, fields, words):
    """Every field is honoured for the row's type or the row is refused, naming row and field."""
    with pytest.raises(ValueError) as err:
        _row(default, **fields)
    text = str(err.value)
    assert text.startswith("ParamSpec 'p': "), text
    for word in words:
        assert word in text, (text, word)


def test_malformed_rows_are_refused():
    """A row without a name or description, or with flags that are not booleans."""
    with pytest.raises(ValueError, match='name must be a non-empty string'):
        ParamSpec('', 1.0, 'A parameter.')
    with pytest.raises(ValueError, match='description must be a non-empty string'):
        ParamSpec('p', 1.0, '  ')
    with pytest.raises(ValueError, match='read_only must be true or false'):
        ParamSpec('p', 1.0, 'A parameter.', read_only=1)
    with pytest.raises(ValueError, match='open_low must be true or false'):
        ParamSpec('p', 1.0, 'A parameter.', low=0.0, open_low='yes')


@pytest.mark.parametrize('default, fields', [
    (True, {}), ('a', {'choices': ('a', 'b')}), (3, {'low': 0, 'high': 5, 'open_low': True}),
    (3, {'choices': (1, 3)}), (1.0, {'low': 0, 'high': 2, 'open_low': True}),
    (1.0, {'choices': (1, 2.5)}), (['a', 'b'], {'length': 2, 'choices': ('a', 'b', 'c')}),
    ([True, False], {'length': 2}), ([1, 2], {'low': 0, 'high': 5, 'positive_elements': True}),
    ([1, 2], {'choices': (1, 2, 3)}), ([1.0], {'low': 0.0, 'high': 2.0, 'open_low': True}),
    ([1.0], {'element_open_range': (0.0, 2.0), 'positive_elements': True}),
    ([1.0, 2.0], {'choices': (1.0, 2.0), 'length': 2}), ((0.5, 1.0), {'length': 2}),
])
def test_every_field_that_applies_builds(default, fields):
    """The fields that apply to a type build, and the default passes its own check."""
    spec = _row(default, **fields)
    assert check_value(spec, default) is None


@pytest.mark.parametrize('default, fields, value, words', [
    # the example: high, open_low and choices used to be ignored on list rows
    ([1.0], {'high': 2.0}, [5.0], ['p must be <= 2.0', '[5.0]']),
    ([1.0], {'low': 0.0, 'high': 2.0}, [1.0, 2.5], ['p must be <= 2.0']),
    ([1.0], {'low': 0.0, 'open_low': True}, [1.0, 0.0], ['p must be > 0.0 (every element)']),
    ([1.0], {'low': 0.0}, [-1.0], ['p must be >= 0.0']),
    ([1.0], {'choices': (1.0, 2.0)}, [1.0, 3.0], ['only values of [1.0, 2.0]', '3.0']),
    ([1.0], {'positive_elements': True}, [0.0], ['positive']),
    ([1.0], {'element_open_range': (0.0, 2.0)}, [2.0], ['p must lie in (0.0, 2.0)']),
    ([1.0], {}, [True], ['finite numbers']),
    ([1.0], {}, [math.nan], ['finite numbers']),
    ([1.0], {}, ['1.0'], ['finite numbers']),
    ([1.0], {'length': 1}, [1.0, 2.0], ['p must have 1 values; got 2']),
    ([1.0], {}, 1.0, ['p must be a list']),
    ([1.0], {}, 'abc', ['p must be a list', "'abc'"]),
    ([1, 2], {}, [1, 2.5], ['p must be integers']),
    ([1, 2], {}, [1, True], ['p must be integers']),
    ([1, 2], {'high': 5}, [1, 6], ['p must be <= 5']),
    ([2, 3], {'low': 1, 'open_low': True}, [1, 2], ['p must be > 1']),
    ([1, 2], {'positive_elements': True}, [0, 2], ['positive']),
    ([1, 2], {'choices': (1, 2)}, [1, 3], ['only values of [1, 2]']),
    (['a'], {}, ['a', 1], ['p must be strings']),
    (['a'], {'choices': ('a', 'b')}, ['a', 'c'], ["only values of ['a', 'b']", "'c'"]),
    ([True], {}, [True, 1], ['p must be true or false values']),
    # scalars
    (True, {}, 1, ['p must be true or false']),
    ('a', {'choices': ('a', 'b')}, 'c', ["p must be one of ['a', 'b']"]),
    ('a', {}, 1, ['p must be a string']),
    (3, {}, 3.0, ['p must be an integer']),
    (3, {}, True, ['p must be an integer']),
    (3, {'choices': (1, 3)}, 2, ['p must be one of [1, 3]']),
    (3, {'low': 0, 'open_low': True}, 0, ['p must be > 0']),
    (3, {'high': 5}, 6, ['p must be <= 5']),
    (1.0, {'choices': (1.0, 2.5)}, 2.0, ['p must be one of [1.0, 2.5]']),
    (1.0, {}, 'x', ['p must be a number']),
    (1.0, {}, True, ['p must be a number']),
    (1.0, {'low': 0.0, 'open_low': True}, 0.0, ['p must be > 0.0']),
    (1.0, {'low': 0.0}, -0.1, ['p must be >= 0.0']),
    (1.0, {'high': 2.0}, 2.1, ['p must be <= 2.0']),
])
def test_every_field_is_honoured_for_every_type(default, fields, value, words):
    """check_value applies every field of the row to a value of its type (elements of a list)."""
    reason = check_value(_row(default, **fields), value)
    assert reason is not None and reason.startswith('p '), reason
    for word in words:
        assert word in reason, (reason, word)


@pytest.mark.parametrize('default, fields, value', [
    ([1.0], {'high': 2.0}, [2.0, -7.0]), ([1.0], {'low': 0.0, 'open_low': True}, [1e-12]),
    ([1.0], {'choices': (1.0, 2.0)}, [2.0, 1.0, 2]), ([1.0], {}, [1, 2]), ([1.0], {}, []),
    ([1, 2], {'low': 1, 'high': 5}, [1, 5]), (['a'], {'choices': ('a', 'b')}, ['b', 'a']),
    ([True], {}, [False]), (3, {'choices': (1, 3)}, 1), (1.0, {'choices': (1.0, 2.5)}, 2.5),
    (1.0, {'low': 0.0, 'open_low': True, 'high': 2.0}, 2), ([1.0, 2.0], {'length': 2}, (1.0, 2)),
])
def test_values_that_meet_every_field_pass(default, fields, value):
    """Closed ends, choices, ints for floats and tuples for lists are accepted."""
    assert check_value(_row(default, **fields), value) is None


def test_check_value_with_another_length():
    """A per-joint row reused for another number of joints keeps every rule but its length."""
    spec = CTRL['beta']
    assert check_value(spec, [0.5] * 6, length=6) is None
    assert check_value(spec, [0.5] * 3, length=6) == 'beta must have 6 values; got 3'
    assert 'beta must lie in (0.0, 2.0)' in check_value(spec, [0.5] * 5 + [2.5], length=6)


def test_coerce_value_widens_integers_for_float_rows_only():
    """-p payload_mass:=5 and [1, 2, 3] for a list of floats mean floats; nothing else changes."""
    assert coerce_value(PLANT['payload_mass'], 5) == 5.0
    assert isinstance(coerce_value(PLANT['payload_mass'], 5), float)
    assert coerce_value(CTRL['K'], [1, 2, 3]) == [1.0, 2.0, 3.0]
    assert coerce_value(CTRL['K'], [1, 2.5, 3]) == [1, 2.5, 3]
    assert coerce_value(CTRL['shift'], 1) == 1 and coerce_value(PLANT['payload_mass'], True)
    assert coerce_value(PLANT['payload_mass'], True) is True


# ------------------------------------------------------------ tables and their cross check

def _gains_fit_n(values):
    if len(values['K']) not in (1, values['n']):
        return f'K must have 1 or {values["n"]} values (one per joint for n = {values["n"]})'
    return None


N_ROW = ParamSpec('n', 2, 'Joints.', low=1, high=10)
K_ROW = ParamSpec('K', [1.0, 2.0], 'Gains.', positive_elements=True)


def test_a_table_checks_its_rows_and_the_combination():
    """ParamTable: a tuple of rows; check() runs each row, then the cross check on the rest."""
    table = ParamTable((N_ROW, K_ROW), cross_check=_gains_fit_n)
    assert isinstance(table, tuple) and list(table) == [N_ROW, K_ROW]
    assert table.cross_check is _gains_fit_n and cross_check_of(table) is _gains_fit_n
    assert cross_check_of((N_ROW, K_ROW)) is None
    d = table.defaults()
    assert d == {'n': 2, 'K': [1.0, 2.0]}
    d['K'].append(3.0)
    assert K_ROW.default == [1.0, 2.0]                     # defaults are copies
    assert table.check({}) is None and table.check({'n': 1, 'K': [3.0]}) is None
    assert table.check({'n': 3}) == 'K must have 1 or 3 values (one per joint for n = 3)'
    assert table.check({'n': 3, 'K': [1.0, 2.0, 3.0]}) is None
    assert table.check({'n': 0}) == 'n must be >= 1; got 0'       # rows first
    assert table.check({'K': [0.0]}).startswith('K must be positive')
    assert table.check({'m': 1}).startswith("no parameter 'm'; known: ['K', 'n']")
    assert check_values((N_ROW, K_ROW), {'n': 3}) is None         # a plain tuple: rows only


def test_a_table_is_refused_when_built_with_duplicates_or_failing_defaults():
    """Unique names, ParamSpec rows, and defaults that pass the cross check."""
    with pytest.raises(ValueError, match=r"declares \['n'\] more than once"):
        ParamTable((N_ROW, K_ROW, N_ROW))
    with pytest.raises(TypeError, match='holds ParamSpec rows'):
        ParamTable((N_ROW, ('K', [1.0])))
    with pytest.raises(ValueError, match='fail its cross check: K must have 1 or 3 values'):
        ParamTable((dataclasses.replace(N_ROW, default=3), K_ROW), cross_check=_gains_fit_n)


def test_list_constraints_are_described():
    """ros2 param describe shows the list rows' bounds, open ends and choices."""
    from ilc_ros.ros.parameters import constraint_text
    assert constraint_text(_row([1.0], high=2.0)) == 'every element <= 2.0'
    assert constraint_text(_row([1.0], low=0.0, high=2.0)) == 'every element in [0.0, 2.0]'
    assert constraint_text(_row([1.0], low=0.0, open_low=True, high=2.0, length=1)) == \
        'exactly 1 values; every element in (0.0, 2.0]'
    assert constraint_text(_row([1.0], low=0.0, open_low=True)) == 'every element > 0.0'
    assert constraint_text(_row(['a'], choices=('a', 'b'))) == "every element one of ['a', 'b']"
    assert constraint_text(_row(3, choices=(1, 3))) == 'one of [1, 3]'
    pytest.importorskip('rcl_interfaces.msg')
    from ilc_ros.ros.parameters import descriptor
    d = descriptor(_row([1, 2], low=0, high=5, choices=(1, 2, 5), read_only=True))
    assert d.additional_constraints == ('every element in [0, 5]; every element one of '
                                        '[1, 2, 5]; read-only while running: set at start-up '
                                        '(YAML or -p)')
    assert d.description == 'A parameter. Each one of [1, 2, 5].'
    assert not d.integer_range and not d.floating_point_range      # ROS ranges are scalars'
    assert descriptor(_row('a', choices=('a', 'b'))).description == \
        "A parameter. One of ['a', 'b']."


def test_the_node_runs_the_tables_cross_check_then_its_own(ros):
    """ParameterTable: the table's check across rows at start-up and every set, then the node's."""
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from ilc_ros.core.errors import IlcConfigError
    from ilc_ros.ros.parameters import ParameterTable
    table = ParamTable((N_ROW, K_ROW), cross_check=_gains_fit_n)
    seen = []

    def node_check(values):
        seen.append(dict(values))
        return 'K must not exceed 100' if max(values['K']) > 100 else None

    with pytest.raises(IlcConfigError, match=r'invalid parameters: K must have 1 or 3 values'):
        ParameterTable(Node('bad', context=ros.context,
                            parameter_overrides=[Parameter('n', value=3)]), table)
    node = ros.add(Node('good', context=ros.context,
                        parameter_overrides=[Parameter('n', value=3),
                                             Parameter('K', value=[1, 2, 3])]))
    changed = []
    params = ParameterTable(node, table, node_check, on_change=changed.append)
    assert params['K'] == [1.0, 2.0, 3.0] and params['n'] == 3
    result = node.set_parameters([Parameter('n', value=2)])[0]
    assert not result.successful and 'K must have 1 or 2 values' in result.reason
    assert node.get_parameter('n').value == 3
    result = node.set_parameters_atomically([Parameter('n', value=2),
                                             Parameter('K', value=[5.0])])
    assert result.successful and params['n'] == 2 and params['K'] == [5.0]
    result = node.set_parameters([Parameter('K', value=[500.0])])[0]
    assert not result.successful and result.reason == 'K must not exceed 100'
    assert all(len(v['K']) in (1, v['n']) for v in seen)      # the node's check came second
    assert changed == [['n', 'K']] and params.take_changes() == {'n': 2, 'K': [5.0]}
    assert params.take_changes() == {}


def test_an_unset_list_is_declared_by_type_and_filled_in_by_the_node():
    """element_kind: an empty default means "not given"; any length passes while it is empty."""
    row = ParamSpec('K', [], 'gains, sized by the node when unset', positive_elements=True,
                    element_kind=float)
    assert row.automatic and row.kind is float
    assert check_value(row, []) is None
    assert check_value(row, [1.0, 2.0], length=2) is None
    assert 'must have 3 values' in check_value(row, [1.0, 2.0], length=3)
    assert 'positive' in check_value(row, [1.0, -2.0])
    assert 'must be finite numbers' in check_value(row, ['a'])


def test_a_node_declares_an_unset_list_empty(ros):
    """An automatic row is an empty list until given (get works); given, it is checked."""
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from ilc_ros.core.errors import IlcConfigError
    from ilc_ros.ros.parameters import ParameterTable
    row = ParamSpec('K', [], 'gains, sized by the node when unset', positive_elements=True,
                    element_kind=float)
    unset = ros.add(Node('unset', context=ros.context))
    params = ParameterTable(unset, (row,))
    assert params['K'] == [] and list(unset.get_parameter('K').value) == []
    node = ros.add(Node('given', context=ros.context,
                        parameter_overrides=[Parameter('K', value=[1.0, 2.0])]))
    params = ParameterTable(node, (row,), on_change=lambda names: None)
    assert params['K'] == [1.0, 2.0]
    result = node.set_parameters([Parameter('K', value=[3.0])])[0]
    assert result.successful and params['K'] == [3.0]
    result = node.set_parameters([Parameter('K', value=[-3.0])])[0]
    assert not result.successful and 'positive' in result.reason
    with pytest.raises(IlcConfigError, match='positive'):
        ParameterTable(Node('bad', context=ros.context,
                            parameter_overrides=[Parameter('K', value=[-1.0])]), (row,))


#: Per system: the learning gains, learning-law settings and trial count (settable between
#: trials), by node role.
SETTABLE = {
    'kuc1991': {'controller': ('K', 'L', 'beta', 'shift', 'law', 'model_error', 'noilc_q_e',
                               'noilc_r', 'pdq_kp', 'pdq_kd', 'pdq_cutoff', 'learning_enabled'),
                'plant': ('n_trials', 'payload_mass')},
    'arm': {'controller': ('K', 'L', 'beta', 'shift', 'law', 'model_error', 'noilc_r',
                           'pdq_kp', 'learning_enabled'), 'plant': ('n_trials',)},
    'jiang2002': {'controller': ('Kd', 'gain', 'kernel', 'a', 'learning_error', 'deadzone',
                                 'eps0', 'G', 'box', 'learn_depth', 'learning_enabled',
                                 'q_cutoff', 'depth_leak', 'learning_shift'),
                  'plant': ('n_trials',)},
    'spacearm': {'controller': ('Lambda', 'KD_attitude', 'KD_arm', 'gamma', 'leakage', 'K',
                                'L', 'beta', 'shift', 'learning_enabled'),
                 'plant': ('n_trials',)},
    'tseng1991': {'plant': ('n_trials',)},
}


def test_every_row_says_when_a_change_takes_effect():
    """Every row of every table: applies one of APPLIES, agreeing with read_only.

    The gains, law settings and trial counts are settable; the trial grid, the memory file and
    the recorder's settings are start-only, with the reason.
    """
    from ilc_ros.core.params import APPLIES
    for spec in ALL_SPECS:
        assert spec.applies in APPLIES, spec.name
        assert spec.read_only == (spec.applies == 'start_only'), spec.name
        assert spec.settable == (spec.applies != 'start_only')
    for system in all_systems():
        for node in system.nodes:
            table = spec_table(node.table)
            for name in SETTABLE.get(system.name, {}).get(node.role, ()):
                assert table[name].settable, (system.name, node.role, name)
            if node.role == 'plant':
                assert not table['t_f'].settable and not table['dt'].settable
                assert 'trial grid' in table['t_f'].why
            if 'memory_path' in table:
                assert not table['memory_path'].settable and table['memory_path'].why
                assert not table['managed'].settable
        if system.name == 'tseng1991':
            assert all(s.settable for s in system.node('controller').table
                       if s.name != 'camera_frame')
    assert not any(s.settable for s in RECORDER_PARAMS)


def test_applies_is_checked_when_the_row_is_built():
    """Refused: a read-only row with another timing, an unknown timing, a settable row's why."""
    from ilc_ros.core.params import applying
    with pytest.raises(ValueError, match='applies at start only'):
        ParamSpec('p', 1.0, 'A parameter.', read_only=True, applies='next_trial')
    with pytest.raises(ValueError, match='applies must be one of'):
        ParamSpec('p', 1.0, 'A parameter.', applies='sometimes')
    with pytest.raises(ValueError, match='why applies to a start_only row only'):
        ParamSpec('p', 1.0, 'A parameter.', why='because')
    row = ParamSpec('p', 1.0, 'A parameter.', applies='start_only', why='because')
    assert row.read_only and not row.settable
    assert ParamSpec('p', 1.0, 'A parameter.', read_only=True).applies == 'start_only'
    assert ParamSpec('p', 1.0, 'A parameter.').applies == 'next_trial'
    again = applying(row, 'immediately')
    assert again.applies == 'immediately' and not again.read_only and again.why == ''
