"""ROS parameters from the parameter tables: descriptors, declaration, and every later change.

Each :class:`~ilc_ros.core.params.ParamSpec` row becomes a declared parameter whose descriptor
shows its description and constraints where ROS tools show them (``ros2 param describe``):
scalar ranges as ``integer_range`` / ``floating_point_range`` (rclpy enforces them), open bounds,
choices and array constraints (length, element bounds) as ``additional_constraints``. Values
are checked by the table's one check (:func:`~ilc_ros.core.params.check_value`) at start-up and
at every set.
"""

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.exceptions import ParameterException
from rclpy.parameter import Parameter

from ilc_ros.core.errors import IlcConfigError
from ilc_ros.core.params import check_value, spec_table


def constraint_text(spec):
    """Human-readable constraints of a spec ('' if none)."""
    parts = []
    if isinstance(spec.default, (list, tuple)):
        if spec.length is not None:
            parts.append(f'exactly {spec.length} values')
        if spec.positive_elements:
            parts.append('every element > 0')
        if spec.element_open_range is not None:
            lo, hi = spec.element_open_range
            parts.append(f'every element in ({lo}, {hi})')
        if spec.low is not None:
            parts.append(f'every element >= {spec.low}')
    elif not isinstance(spec.default, bool):
        if spec.low is not None or spec.high is not None:
            lo = '(' if spec.open_low else '['
            low = '-inf' if spec.low is None else spec.low
            high = 'inf)' if spec.high is None else f'{spec.high}]'
            parts.append(f'in {lo}{low}, {high}')
        if spec.choices:
            parts.append(f'one of {list(spec.choices)}')
    if spec.read_only:
        parts.append('read-only: set at start-up (YAML or -p)')
    return '; '.join(parts)


def descriptor(spec):
    """Build the ``ParameterDescriptor`` of a spec (description, ranges, constraints)."""
    text = spec.description
    if spec.choices:
        text += f' One of {list(spec.choices)}.'
    d = ParameterDescriptor(description=text, read_only=spec.read_only,
                            additional_constraints=constraint_text(spec))
    scalar = not isinstance(spec.default, (bool, list, tuple, str))
    if scalar and spec.low is not None and spec.high is not None:
        # Inclusive in ROS; an open lower bound is enforced by check_value on top.
        if isinstance(spec.default, int):
            d.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high),
                                            step=0)]
        else:
            d.floating_point_range = [FloatingPointRange(
                from_value=float(spec.low), to_value=float(spec.high), step=0.0)]
    return d


def _coerce(spec, value):
    """Accept integers for a double (``-p payload_mass:=5``), as a user expects."""
    if isinstance(spec.default, float) and isinstance(value, int) \
            and not isinstance(value, bool):
        return float(value)
    if isinstance(spec.default, (list, tuple)) and spec.default \
            and isinstance(spec.default[0], float) and isinstance(value, (list, tuple)) \
            and all(isinstance(v, int) and not isinstance(v, bool) for v in value):
        return [float(v) for v in value]
    return value


def _type_name(value):
    if isinstance(value, bool):
        return 'a boolean'
    if isinstance(value, int):
        return 'an integer'
    if isinstance(value, float):
        return 'a number'
    if isinstance(value, str):
        return 'a string'
    if isinstance(value, (list, tuple)):
        return 'a list'
    return type(value).__name__


def _expected(spec):
    d = spec.default
    if isinstance(d, (list, tuple)):
        kind = 'numbers' if d and isinstance(d[0], float) else 'values'
        n = f'{spec.length} ' if spec.length else ''
        return f'a list of {n}{kind} like {list(d)}'
    return f'{_type_name(d)} like {d!r}'


class ParameterTable:
    """Declares a node's parameters from a spec table and guards every later change.

    ``cross_check(values) -> reason or None`` validates combinations; ``on_change(names)`` runs
    after an accepted set. Unknown names are never rejected (rclpy's advice). A start-up value
    of the wrong type or out of range raises :class:`IlcConfigError` naming the parameter, the
    value and what is expected (the node's ``main`` prints it and exits with code 1).
    """

    def __init__(self, node, specs, cross_check=None, on_change=None):
        self._node = node
        self._specs = spec_table(specs)
        self._cross_check = cross_check
        self._on_change = on_change
        overrides = node._parameter_overrides
        values = {}
        for spec in specs:
            given = overrides.get(spec.name)
            if given is not None and given.type_ != Parameter.Type.NOT_SET:
                value = _coerce(spec, given.value)
                reason = check_value(spec, value)
                if reason:
                    raise IlcConfigError(f'invalid parameter: {reason} (expected '
                                         f'{_expected(spec)})')
                if value is not given.value:
                    overrides[spec.name] = Parameter(spec.name, value=value)
            try:
                value = node.declare_parameter(spec.name, spec.default, descriptor(spec)).value
            except ParameterException as exc:
                raise IlcConfigError(f'invalid parameter {spec.name}: {exc}') from None
            reason = check_value(spec, value)
            if reason:
                raise IlcConfigError(f'invalid parameter: {reason}')
            values[spec.name] = value
        if cross_check is not None:
            reason = cross_check(values)
            if reason:
                raise IlcConfigError(f'invalid parameters: {reason}')
        self.values = values
        node.add_on_set_parameters_callback(self._validate)
        node.add_post_set_parameters_callback(self._accepted)

    def _validate(self, params):
        candidate = dict(self.values)
        for p in params:
            spec = self._specs.get(p.name)
            if spec is None:
                continue
            if p.type_ == Parameter.Type.NOT_SET:
                return SetParametersResult(successful=False,
                                           reason=f'{p.name} cannot be undeclared')
            reason = check_value(spec, p.value)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
            candidate[p.name] = p.value
        if self._cross_check is not None:
            reason = self._cross_check(candidate)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def _accepted(self, params):
        changed = []
        for p in params:
            if p.name in self._specs:
                self.values[p.name] = p.value
                changed.append(p.name)
        if changed and self._on_change is not None:
            self._on_change(changed)

    def __getitem__(self, name):
        return self.values[name]
