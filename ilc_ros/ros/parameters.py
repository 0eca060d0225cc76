"""ROS parameters from the parameter tables: descriptors, declaration, and every later change.

Each :class:`~ilc_ros.core.params.ParamSpec` row becomes a declared parameter whose descriptor
shows its description and constraints where ROS tools show them (``ros2 param describe``):
scalar ranges as ``integer_range`` / ``floating_point_range`` (rclpy enforces them), open bounds,
choices and array constraints (length, every element's bounds and choices) as
``additional_constraints``, followed by when a change takes effect (the row's ``applies``:
``next_trial``, ``immediately``, or ``start_only``, which is also the descriptor's
``read_only``). Values are checked by the table's one check
(:func:`~ilc_ros.core.params.check_value`, then the table's check across rows) at start-up and
at every set; a set of a ``start_only`` row is refused with ``<name> is read-only while
running`` and the row's reason.
"""

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.exceptions import ParameterException
from rclpy.parameter import Parameter

from ilc_ros.core.errors import IlcConfigError
from ilc_ros.core.params import (applies_text, applying, check_value, choices_note,
                                 coerce_value, cross_check_of, spec_table)


def _element_bounds(spec):
    """``every element >= low`` (``> low``), ``<= high`` or ``in [low, high]`` ('' if none)."""
    if spec.low is None and spec.high is None:
        return ''
    if spec.high is None:
        return f'every element {">" if spec.open_low else ">="} {spec.low}'
    if spec.low is None:
        return f'every element <= {spec.high}'
    return f'every element in {"(" if spec.open_low else "["}{spec.low}, {spec.high}]'


def constraint_text(spec):
    """Human-readable constraints of a spec ('' if none).

    Lists show their length and every element rule (positive, open range, bounds, choices);
    scalars their range (open ends shown) and choices. (The descriptor adds when a change
    takes effect: :func:`~ilc_ros.core.params.applies_text`.)
    """
    parts = []
    if spec.is_list:
        if spec.automatic:
            parts.append('unset: filled in by the node')
        if spec.length is not None:
            parts.append(f'exactly {spec.length} values')
        if spec.positive_elements:
            parts.append('every element > 0')
        if spec.element_open_range is not None:
            lo, hi = spec.element_open_range
            parts.append(f'every element in ({lo}, {hi})')
        bounds = _element_bounds(spec)
        if bounds:
            parts.append(bounds)
        if spec.choices:
            parts.append(f'every element one of {list(spec.choices)}')
    elif not isinstance(spec.default, bool):
        if spec.low is not None or spec.high is not None:
            lo = '(' if spec.open_low else '['
            low = '-inf' if spec.low is None else spec.low
            high = 'inf)' if spec.high is None else f'{spec.high}]'
            parts.append(f'in {lo}{low}, {high}')
        if spec.choices:
            parts.append(f'one of {list(spec.choices)}')
    return '; '.join(parts)


def descriptor(spec):
    """Build the ``ParameterDescriptor`` of a spec (description, ranges, constraints, timing)."""
    text = spec.description + choices_note(spec)
    constraints = '; '.join(t for t in (constraint_text(spec), applies_text(spec)) if t)
    d = ParameterDescriptor(description=text, read_only=spec.read_only,
                            additional_constraints=constraints)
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

    The table's own check across rows (:class:`~ilc_ros.core.params.ParamTable`'s
    ``cross_check``, the one the batch path runs too) and then the node's
    ``cross_check(values) -> reason or None`` validate combinations; ``on_change(names)`` runs
    after an accepted set. Unknown names are never rejected (rclpy's advice). A start-up value
    of the wrong type or out of range raises :class:`IlcConfigError` naming the parameter, the
    value and what is expected (the node's ``main`` prints it and exits with code 1).

    When changes take effect is the rows' ``applies``; ``applies`` here overrides it for this
    node (``{name: (applies, why)}``: a row the node reads at start-up only). A node without
    ``on_change`` applies only ``immediately`` rows (it reads them at every use): its
    ``next_trial`` rows are declared ``start_only``. A ``start_only`` row is read-only in its
    descriptor and a set is refused with ``<name> is read-only while running`` and the reason.
    Accepted changes are collected until :meth:`take_changes` (the node applies them at a trial
    boundary and records them with that trial).
    """

    def __init__(self, node, specs, cross_check=None, on_change=None, applies=None):
        self._node = node
        rows = []
        for spec in specs:
            if spec.name in (applies or {}):
                when, why = applies[spec.name]
                spec = applying(spec, when, why)
            elif on_change is None and spec.applies == 'next_trial':
                spec = applying(spec, 'start_only', 'this node reads it at start-up only')
            rows.append(spec)
        self.specs = tuple(rows)
        self._specs = spec_table(rows)
        self.changes = {}
        self._checks = tuple(c for c in (cross_check_of(specs), cross_check) if c is not None)
        self._on_change = on_change
        overrides = node._parameter_overrides
        values = {}
        for spec in rows:
            given = overrides.get(spec.name)
            if given is not None and given.type_ != Parameter.Type.NOT_SET:
                value = coerce_value(spec, given.value)
                reason = check_value(spec, value)
                if reason:
                    raise IlcConfigError(f'invalid parameter: {reason} (expected '
                                         f'{_expected(spec)})')
                if value is not given.value:
                    overrides[spec.name] = Parameter(spec.name, value=value)
            try:
                if spec.automatic:
                    # Empty until a value is given (the node fills it in). rclpy types an empty
                    # list as a byte array, so the row is declared dynamically typed; the check
                    # still takes only a list of the row's kind.
                    d = descriptor(spec)
                    d.dynamic_typing = True
                    param = node.declare_parameter(spec.name, [], d)
                    value = list(param.value) if param.value is not None else []
                else:
                    value = node.declare_parameter(spec.name, spec.default,
                                                   descriptor(spec)).value
            except ParameterException as exc:
                raise IlcConfigError(f'invalid parameter {spec.name}: {exc}') from None
            reason = check_value(spec, value)
            if reason:
                raise IlcConfigError(f'invalid parameter: {reason}')
            values[spec.name] = value
        reason = self._cross_check(values)
        if reason:
            raise IlcConfigError(f'invalid parameters: {reason}')
        self.values = values
        self._explain_read_only(node)
        node.add_pre_set_parameters_callback(self._coerce)
        node.add_on_set_parameters_callback(self._validate)
        node.add_post_set_parameters_callback(self._accepted)

    def _coerce(self, params):
        """Widen integers to floats for float rows (``ros2 param set ... payload_mass 2``).

        rclpy refuses a value whose type differs from the declared one before any check runs;
        as at start-up, an integer (or a list of them) for a float row is what the user means.
        """
        out = []
        for p in params:
            spec = self._specs.get(p.name)
            if spec is None or spec.kind is not float or p.type_ in (
                    Parameter.Type.NOT_SET, Parameter.Type.DOUBLE, Parameter.Type.DOUBLE_ARRAY):
                out.append(p)
                continue
            value = p.value if isinstance(p.value, (int, str, bool)) else list(p.value)
            value = coerce_value(spec, value)
            out.append(Parameter(p.name, value=value) if isinstance(value, float) or (
                isinstance(value, list) and value and isinstance(value[0], float)) else p)
        return out

    def _explain_read_only(self, node):
        """Make rclpy's refusal of a read-only row say why (``read-only while running: ...``)."""
        apply = getattr(node, '_apply_descriptor', None)
        if apply is None:
            return
        specs = self._specs

        def explained(parameter, descriptor=None, check_read_only=True):
            result = apply(parameter, descriptor, check_read_only)
            spec = specs.get(parameter.name)
            if not result.successful and spec is not None and not spec.settable \
                    and check_read_only:
                result.reason = (f'{spec.name} is read-only while running'
                                 + (f': {spec.why}' if spec.why else '')
                                 + '; set it at start-up (YAML or -p)')
            return result
        node._apply_descriptor = explained

    def spec(self, name):
        """Return the row of ``name`` as this node declared it (its ``applies`` included)."""
        return self._specs[name]

    def take_changes(self):
        """Return ``{name: value}`` accepted since the last call (and forget them)."""
        changes, self.changes = self.changes, {}
        return changes

    def _validate(self, params):
        candidate = dict(self.values)
        for p in params:
            spec = self._specs.get(p.name)
            if spec is None:
                continue
            if p.type_ == Parameter.Type.NOT_SET:
                return SetParametersResult(successful=False,
                                           reason=f'{p.name} cannot be undeclared')
            value = list(p.value) if spec.automatic and p.value is not None else p.value
            reason = check_value(spec, value)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
            candidate[p.name] = value
        reason = self._cross_check(candidate)
        if reason:
            return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def _cross_check(self, values):
        """Return the first reason of the table's and the node's checks across rows (or None)."""
        for check in self._checks:
            reason = check(values)
            if reason:
                return reason
        return None

    def _accepted(self, params):
        changed = []
        for p in params:
            if p.name in self._specs:
                self.values[p.name] = p.value
                self.changes[p.name] = p.value
                changed.append(p.name)
        if changed and self._on_change is not None:
            self._on_change(changed)

    def __getitem__(self, name):
        return self.values[name]


#: rclpy's own parameters (every node declares or accepts them; ``ros2 param dump`` writes them).
ROS_PARAMETERS = ('use_sim_time', 'start_type_description_service')


def unknown_parameter(given, own, others=()):
    """Return the one line naming the first parameter no node declares (None if there is none).

    Parameters
    ----------
    given : iterable of str
        The names a node was given at start-up (``-p``, its parameter file sections).
    own : iterable of str
        The names the node declares; the closest known name is sought among them first.
    others : iterable of str
        The names the other nodes of its system declare: a shared (``/**``) section gives
        every node all of them, so they are not unknown.
    """
    import difflib
    own, others = set(own), set(others)
    for name in sorted(given):
        if name in own or name in others or name in ROS_PARAMETERS or \
                name.startswith('qos_overrides.'):
            continue
        near = (difflib.get_close_matches(name, sorted(own), n=1)
                or difflib.get_close_matches(name, sorted(others - own), n=1)
                or difflib.get_close_matches(name, sorted(own | others), n=1, cutoff=0.0))
        hint = f' (closest known: {near[0]!r})' if near else ''
        return f'unknown parameter {name!r}{hint}: no node declares it'
    return None


def applied_values(changes):
    """Return accepted changes ``{name: value}`` as plain values (lists, not arrays) to report."""
    return {name: value if isinstance(value, (bool, int, float, str)) else list(value)
            for name, value in sorted(changes.items())}
