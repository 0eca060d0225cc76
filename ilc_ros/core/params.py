"""Parameter tables: every node parameter with its default, description, range and check.

A :class:`ParamSpec` row becomes a declared ROS parameter with a descriptor (description, range,
read-only flag). Checks return a reason naming the parameter, used both at start-up (the node
refuses to start) and for every later set (rclpy returns the reason, the old value stays).
The tables themselves live with their systems (``ilc_ros/systems/<name>/params.py``); this
module holds the row type, the one value check every table uses, the table type with its
check across rows, and the timing rows every plant shares. It never imports rclpy (the ROS
descriptors are built in :mod:`ilc_ros.ros.parameters`).

The row's type is its default's: ``bool``, ``int``, ``float``, ``str`` or a non-empty list of
one of them; an empty list default (with ``element_kind``) is a list that the node fills
in itself when it is not given (e.g. gains sized from the robot's model). Every field of a
row is honoured for that type by :func:`check_value`, or the row is refused when it is built
(``ValueError`` naming the row and the field):

=====================  ===================================  ==============================
field                  scalars                              lists (every element)
=====================  ===================================  ==============================
``low``, ``high``      int, float (int rows: integer ends)  int, float elements
``open_low``           where ``low`` is given               where ``low`` is given
``choices``            int, float, str                      int, float, str elements
``length``             refused                              any list
``positive_elements``  refused (use ``low=0, open_low``)    int, float elements
``element_open_range`` refused (use ``low``/``high``)       float elements
=====================  ===================================  ==============================

A default must pass its own check. A :class:`ParamTable` adds a check across the rows (a
length that depends on another row, two values that must agree), run by the nodes
(:class:`ilc_ros.ros.parameters.ParameterTable`) and the batch path
(:meth:`ilc_ros.systems.base.SystemSpec.settings`) alike.
"""

import dataclasses
from dataclasses import dataclass
import math

#: When a change of a parameter takes effect (:attr:`ParamSpec.applies`).
APPLIES = ('next_trial', 'immediately', 'start_only')
APPLIES_TEXT = {
    'next_trial': 'takes effect at the next trial boundary (recorded with that trial)',
    'immediately': 'takes effect at once (the next sample, image or use)',
    'start_only': 'read-only while running: set at start-up (YAML or -p)',
}

_KINDS = (bool, int, float, str)        # bool before int: a bool is an int in Python


def _kind_of(value):
    """Return the first of bool, int, float, str that ``value`` is an instance of (or None)."""
    return next((k for k in _KINDS if isinstance(value, k)), None)


def _is_number(value):
    return isinstance(value, (int, float)) and not isinstance(value, bool)


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: name, default (typed literal), description, constraints.

    Attributes
    ----------
    name : str
        Parameter name.
    default : bool, int, float, str or list of one of them
        The default; its type is the parameter's type.
    description : str
        What it is, with its unit.
    read_only : bool
        Set at start-up only (YAML or ``-p``): the same as ``applies='start_only'``.
    applies : str, optional
        When a change made while the node runs (``ros2 param set``) takes effect, one of
        :data:`APPLIES`: ``next_trial`` (the node applies it at the next trial boundary and
        records it with that trial), ``immediately`` (read at every use) or ``start_only``
        (refused while running: the ROS descriptor is read-only). Default: ``start_only`` for
        a ``read_only`` row, else ``next_trial``.
    why : str, optional
        Why a ``start_only`` row cannot change while running (shown by ``ros2 param
        describe``).
    low, high : int or float, optional
        Inclusive bounds of a number, or of every element of a list of numbers (also put in
        the ROS descriptor of a scalar).
    open_low : bool
        Exclude ``low`` itself.
    choices : tuple, optional
        The allowed values (of every element, for a list).
    length : int, optional
        Exact length of a list.
    positive_elements : bool
        Every element of a list of numbers > 0.
    element_open_range : tuple of two floats, optional
        Every element of a list of floats in the open interval ``(lo, hi)``.
    element_kind : type, optional
        The element type (bool, int, float, str) of a list whose default is empty: "not
        given, filled in by the node". Declared in ROS as an empty, dynamically typed list.

    Raises
    ------
    ValueError
        A field that does not apply to the row's type, a malformed field, or a default that
        fails its own check (the message names the row).
    """

    name: str
    default: object
    description: str
    read_only: bool = False
    applies: str = None
    why: str = ''
    low: float = None          # inclusive bounds (also put in the descriptor of a scalar)
    high: float = None
    open_low: bool = False     # exclude ``low`` itself
    choices: tuple = None
    length: int = None         # exact length of an array parameter
    positive_elements: bool = False
    element_open_range: tuple = None
    element_kind: type = None

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f'ParamSpec: name must be a non-empty string; got {self.name!r}')
        if self.choices is not None and isinstance(self.choices, list):
            object.__setattr__(self, 'choices', tuple(self.choices))
        problem = self._applies_problem()
        if problem is None and self.applies is None:
            object.__setattr__(self, 'applies', 'start_only' if self.read_only else 'next_trial')
        elif problem is None and self.applies == 'start_only':
            object.__setattr__(self, 'read_only', True)
        problem = problem or self._problem()
        if problem is None:
            reason = check_value(self, self.default)
            if reason:
                problem = f'its default fails its own check: {reason}'
        if problem is not None:
            raise ValueError(f'ParamSpec {self.name!r}: {problem}')

    @property
    def is_list(self):
        """Whether the parameter is a list (its default is a list or tuple)."""
        return isinstance(self.default, (list, tuple))

    @property
    def kind(self):
        """Return the type of the value (of every element, for a list): bool, int, float, str."""
        if self.element_kind is not None:
            return self.element_kind
        return _kind_of(self.default[0] if self.is_list else self.default)

    @property
    def automatic(self):
        """Whether the default is empty: a list the node fills in when it is not given."""
        return self.is_list and not self.default

    def _applies_problem(self):
        """Return what is wrong with ``applies``, ``read_only`` and ``why`` (None if nothing)."""
        if not isinstance(self.read_only, bool):
            return f'read_only must be true or false; got {self.read_only!r}'
        if self.applies is not None and self.applies not in APPLIES:
            return f'applies must be one of {list(APPLIES)}; got {self.applies!r}'
        if self.read_only and self.applies not in (None, 'start_only'):
            return f'a read_only row applies at start only, not {self.applies!r}'
        if not isinstance(self.why, str):
            return f'why must be a string; got {self.why!r}'
        when = self.applies or ('start_only' if self.read_only else 'next_trial')
        if self.why and when != 'start_only':
            return 'why applies to a start_only row only'
        return None

    @property
    def settable(self):
        """Whether ``ros2 param set`` may change the row while the node runs."""
        return self.applies != 'start_only'

    def _problem(self):
        """Return what is wrong with the row's fields for its type (None if nothing)."""
        if not isinstance(self.description, str) or not self.description.strip():
            return 'description must be a non-empty string'
        for flag in ('read_only', 'open_low', 'positive_elements'):
            if not isinstance(getattr(self, flag), bool):
                return f'{flag} must be true or false; got {getattr(self, flag)!r}'
        if self.element_kind is not None:
            if self.element_kind not in _KINDS:
                return f'element_kind must be bool, int, float or str; got {self.element_kind!r}'
            if not self.is_list or self.default:
                return 'element_kind applies to a list with an empty default only'
        if self.is_list:
            if not self.default and self.element_kind is None:
                return ('an empty list default needs element_kind (the element type); '
                        'otherwise its elements give the type')
            kinds = {_kind_of(v) for v in self.default} or {self.element_kind}
            if None in kinds or len(kinds) > 1:
                return (f'a list default must hold values of one type (bool, int, float or '
                        f'str); got {list(self.default)!r}')
        elif _kind_of(self.default) is None:
            return (f'default must be a bool, int, float, str or a list of one of them; got '
                    f'{type(self.default).__name__} {self.default!r}')
        kind = self.kind
        numeric = kind in (int, float)
        what = ('an int' if kind is int else f'a {kind.__name__}') + (
            ' list' if self.is_list else '')
        for bound in ('low', 'high'):
            value = getattr(self, bound)
            if value is None:
                continue
            if not numeric:
                return f'{bound} does not apply to {what} parameter'
            if not _is_number(value) or not math.isfinite(value):
                return f'{bound} must be a finite number; got {value!r}'
            if kind is int and not isinstance(value, int):
                return f'{bound} of {what} parameter must be an integer; got {value!r}'
        if self.open_low and self.low is None:
            return 'open_low needs low'
        if self.low is not None and self.high is not None and self.low > self.high:
            return f'low ({self.low}) must not exceed high ({self.high})'
        if self.choices is not None:
            if kind is bool:
                return f'choices do not apply to {what} parameter'
            if not isinstance(self.choices, tuple) or not self.choices:
                return f'choices must be a non-empty tuple; got {self.choices!r}'
            wrong = [c for c in self.choices
                     if not (_is_number(c) if kind is float else _kind_of(c) is kind)]
            if wrong:
                return (f"choices must match the default's type ({kind.__name__}); got "
                        f'{wrong!r}')
        if self.length is not None:
            if not self.is_list:
                return f'length applies to lists only, not to {what} parameter'
            if isinstance(self.length, bool) or not isinstance(self.length, int) \
                    or self.length < 1:
                return f'length must be an integer >= 1; got {self.length!r}'
        if self.positive_elements and not (self.is_list and numeric):
            return (f'positive_elements applies to lists of numbers only, not to {what} '
                    'parameter' + ('' if self.is_list else ' (use low=0, open_low=True)'))
        if self.element_open_range is not None:
            if not (self.is_list and kind is float):
                return (f'element_open_range applies to lists of floats only, not to {what} '
                        'parameter' + ('' if self.is_list else ' (use low and high)'))
            r = self.element_open_range
            if not isinstance(r, tuple) or len(r) != 2 or not all(
                    _is_number(v) and math.isfinite(v) for v in r) or not r[0] < r[1]:
                return f'element_open_range must be a pair (lo, hi) with lo < hi; got {r!r}'
        return None


def applying(spec, applies, why=''):
    """Return a copy of ``spec`` whose changes take effect ``applies`` (one of APPLIES).

    ``why``: for ``start_only``, why it cannot change while running.
    """
    return dataclasses.replace(spec, read_only=applies == 'start_only', applies=applies,
                               why=why if applies == 'start_only' else '')


def applies_text(spec):
    """Return when a change of the row takes effect, as ``ros2 param describe`` shows it."""
    text = APPLIES_TEXT[spec.applies]
    return f'{text} ({spec.why})' if spec.applies == 'start_only' and spec.why else text


def _element_reason(spec, values):
    """Return why the elements of a list value break the row's rules (None if they do not)."""
    name, kind = spec.name, spec.kind
    if kind is float:
        if not all(_is_number(v) and math.isfinite(v) for v in values):
            return f'{name} must be finite numbers; got {values}'
    elif kind is int:
        if not all(_kind_of(v) is int for v in values):
            return f'{name} must be integers; got {values!r}'
    elif kind is bool:
        if not all(isinstance(v, bool) for v in values):
            return f'{name} must be true or false values; got {values!r}'
    elif not all(isinstance(v, str) for v in values):
        return f'{name} must be strings; got {values!r}'
    if spec.positive_elements and any(v <= 0 for v in values):
        return f'{name} must be positive (every element > 0); got {values}'
    if spec.element_open_range is not None:
        lo, hi = spec.element_open_range
        if any(not lo < v < hi for v in values):
            return f'{name} must lie in ({lo}, {hi}); got {values}'
    if spec.low is not None:
        if spec.open_low and any(v <= spec.low for v in values):
            return f'{name} must be > {spec.low} (every element); got {values}'
        if any(v < spec.low for v in values):
            return f'{name} must be >= {spec.low}; got {values}'
    if spec.high is not None and any(v > spec.high for v in values):
        return f'{name} must be <= {spec.high}; got {values}'
    if spec.choices is not None and any(v not in spec.choices for v in values):
        return f'{name} must hold only values of {list(spec.choices)}; got {values!r}'
    return None


def check_value(spec, value, length=None):
    """Return None if ``value`` is valid for ``spec``, else a reason naming the parameter.

    Parameters
    ----------
    spec : ParamSpec
        The row.
    value : object
        The value to check.
    length : int, optional
        For a list row: the length to require instead of the row's own (a per-joint row
        reused for another number of joints); every other rule of the row still applies.
    """
    name = spec.name
    if spec.is_list:
        sequence = isinstance(value, (list, tuple)) or (
            hasattr(value, '__len__') and not isinstance(value, (str, bytes)))
        values = list(value) if sequence else None
        if values is None:
            return f'{name} must be a list; got {value!r}'
        if spec.automatic and not values:
            return None                 # not given: the node fills it in
        length = spec.length if length is None else length
        if length is not None and len(values) != length:
            return f'{name} must have {length} values; got {len(values)}'
        return _element_reason(spec, values)
    if isinstance(spec.default, bool):
        if not isinstance(value, bool):
            return f'{name} must be true or false; got {value!r}'
        return None
    if isinstance(spec.default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            return f'{name} must be an integer; got {value!r}'
    elif isinstance(spec.default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return f'{name} must be a number; got {value!r}'
        if not math.isfinite(value):
            return f'{name} must be finite; got {value}'
    elif isinstance(spec.default, str) and not isinstance(value, str):
        return f'{name} must be a string; got {value!r}'
    if spec.low is not None:
        if spec.open_low and value <= spec.low:
            return f'{name} must be > {spec.low}; got {value}'
        if value < spec.low:
            return f'{name} must be >= {spec.low}; got {value}'
    if spec.high is not None and value > spec.high:
        return f'{name} must be <= {spec.high}; got {value}'
    if spec.choices is not None and value not in spec.choices:
        return f'{name} must be one of {list(spec.choices)}; got {value!r}'
    return None


def coerce_value(spec, value):
    """Return ``value`` with integers widened to floats where the row holds floats.

    ``-p payload_mass:=5`` or ``[1, 2, 3]`` for a list of floats is what a user means; any
    other value is returned as it is (the check decides).
    """
    if spec.kind is not float:
        return value
    if not spec.is_list:
        return float(value) if _is_number(value) and isinstance(value, int) else value
    if isinstance(value, (list, tuple)) and value \
            and all(_kind_of(v) is int for v in value):
        return [float(v) for v in value]
    return value


class ParamTable(tuple):
    """A node's parameter table: its rows (a tuple of :class:`ParamSpec`) and a check across them.

    It is a tuple of the rows (iterate it, add rows to it), with unique names, plus
    ``cross_check(values) -> reason or None``: a check of the combination of the values (a
    list whose length depends on another row, values that must agree), called with a complete
    ``{name: value}`` whose every value has passed its own row. The nodes run it at start-up
    and on every set, the batch path (:meth:`ilc_ros.systems.base.SystemSpec.settings`) on
    the settings it returns, so both accept exactly the same values.

    Parameters
    ----------
    specs : iterable of ParamSpec
        The rows.
    cross_check : callable, optional
        ``cross_check(values) -> str or None``.

    Raises
    ------
    ValueError
        A name declared twice, or defaults that fail the cross check.
    TypeError
        A row that is not a ParamSpec.
    """

    def __new__(cls, specs, cross_check=None):
        specs = tuple(specs)
        wrong = [s for s in specs if not isinstance(s, ParamSpec)]
        if wrong:
            raise TypeError(f'a parameter table holds ParamSpec rows; got {wrong[0]!r}')
        names = [s.name for s in specs]
        twice = sorted({n for n in names if names.count(n) > 1})
        if twice:
            raise ValueError(f'parameter table declares {twice} more than once')
        self = super().__new__(cls, specs)
        self.cross_check = cross_check
        if cross_check is not None:
            reason = cross_check(self.defaults())
            if reason:
                raise ValueError(f'the defaults of the parameter table fail its cross check: '
                                 f'{reason}')
        return self

    def defaults(self):
        """Return ``{name: default}`` (lists copied)."""
        return table_defaults(self)

    def check(self, values):
        """Return why ``values`` (some or all names) are not acceptable, or None.

        Each value is checked against its row (an unknown name is a reason too), then the
        defaults updated with ``values`` against the cross check.
        """
        return check_values(self, values)


def table_defaults(specs):
    """Return ``{name: default}`` of a table (lists copied)."""
    return {s.name: list(s.default) if s.is_list else s.default for s in specs}


def cross_check_of(specs):
    """Return the table's check across rows, or None (a plain tuple of rows has none)."""
    return getattr(specs, 'cross_check', None)


def check_values(specs, values):
    """Return why ``values`` are not acceptable for the table ``specs``, or None.

    Parameters
    ----------
    specs : ParamTable or tuple of ParamSpec
        The table.
    values : dict
        ``{name: value}``, some or all of the table's names.

    Returns
    -------
    str or None
        The first reason: a name the table does not have, a value its row refuses, or (when
        every value passes its row) the table's cross check of the defaults updated with
        ``values``.
    """
    table = spec_table(specs)
    for name, value in values.items():
        spec = table.get(name)
        if spec is None:
            return f'no parameter {name!r}; known: {sorted(table)}'
        reason = check_value(spec, value)
        if reason:
            return reason
    cross = cross_check_of(specs)
    if cross is None:
        return None
    return cross({**table_defaults(specs), **values})


def choices_note(spec):
    """Return the sentence naming a row's choices ('' if it has none)."""
    if not spec.choices:
        return ''
    return f' {"Each one" if spec.is_list else "One"} of {list(spec.choices)}.'


_GRID = ('the trial grid is fixed for the run: the controller learns on this trajectory and '
         'sample time, its memory applies to them only')
_MEMORY = 'the memory file is opened when the controller is configured'


def trial_params(t_f, dt, n_trials, state_topic, command_topic):
    """Return the timing and trial-flow parameters every plant simulator has."""
    return (
        ParamSpec('t_f', t_f, 'Trial duration t_f (s); a whole number of samples dt.',
                  low=0.0, open_low=True, high=3600.0, applies='start_only', why=_GRID),
        ParamSpec('dt', dt, 'Sample (servo) period (s): the command is held over each sample.',
                  low=0.0, open_low=True, high=1.0, applies='start_only', why=_GRID),
        ParamSpec('mode', 'lockstep',
                  'lockstep: step when the command for the current sample arrives; realtime: '
                  'step on a wall timer at dt, holding the latest command.',
                  choices=('lockstep', 'realtime')),
        ParamSpec('command_timeout', 2.0,
                  'Lockstep: seconds (wall) to wait for a command before aborting the trial.',
                  low=0.0, open_low=True, high=3600.0),
        ParamSpec('n_trials', n_trials, 'Trials to run, then stop (0: run until stopped).',
                  low=0, high=1000000),
        ParamSpec('exit_when_done', False, 'Shut the node down after the last trial.'),
        ParamSpec('min_subscribers', 1,
                  f'Wait until {state_topic} has this many subscribers and {command_topic} a '
                  'publisher before the first trial.', low=0, high=100),
        ParamSpec('startup_timeout', 60.0,
                  'Seconds (wall) to wait for subscribers before starting anyway (0: forever).',
                  low=0.0, high=3600.0),
        ParamSpec('max_consecutive_aborts', 10,
                  'Stop the run (with an ERROR run status) after this many aborted trials in a '
                  'row (0: never stop).', low=0, high=1000000),
    )


def controller_params(memory_text='Memory file (.npz); empty: keep the memory in RAM only.'):
    """Return the memory and timing parameters every learning controller has."""
    return (
        ParamSpec('memory_path', '', memory_text, applies='start_only', why=_MEMORY),
        ParamSpec('memory_mode', 'auto',
                  'auto: resume from memory_path if it exists, else start fresh; resume: the '
                  'file must exist; new: the file must not exist.',
                  choices=('auto', 'resume', 'new'), applies='start_only', why=_MEMORY),
        ParamSpec('pending_timeout', 5.0,
                  "Seconds (wall) a sample waits for its trial's reference, and a closed trial "
                  "for the plant's verdict, before it is dropped with an error.",
                  low=0.0, open_low=True, high=3600.0, applies='immediately'),
        ParamSpec('gap_timeout', 0.5,
                  'Seconds (wall) a sample ahead of the awaited one waits for the missing '
                  'samples before it is answered anyway (the trial is then not learned from); '
                  "keep it below the plant's command_timeout.",
                  low=0.0, open_low=True, high=3600.0, applies='immediately'),
        ParamSpec('managed', False,
                  'Start as a managed (lifecycle) node: wait unconfigured for ros2 lifecycle '
                  '(or a lifecycle manager) to configure (load the model and memory) and '
                  'activate it. false: configure and activate at start-up, as ros2 run '
                  'expects (the lifecycle services work either way).', applies='start_only',
                  why='it chooses how the node starts'),
    )


_BAG = 'the bag is created at start-up'
RECORDER_PARAMS = (
    ParamSpec('system', 'kuc1991', 'System whose topics and node settings are recorded (a name '
              'of the registry, ilc_ros.systems).', applies='start_only', why=_BAG),
    ParamSpec('bag_path', '', 'Bag folder to create (empty: bags/<time>_<system>).',
              applies='start_only', why=_BAG),
    ParamSpec('chunk_size', 262144, 'MCAP chunk size (bytes).', low=1024, high=1 << 30,
              applies='start_only', why=_BAG),
)


def spec_table(specs):
    """``{name: spec}``."""
    return {s.name: s for s in specs}


def _yaml_float(value):
    text = repr(float(value))
    mantissa, e, exponent = text.partition('e')
    if e and '.' not in mantissa:
        text = f'{mantissa}.0e{exponent}'     # YAML 1.1 reads 1e-09 as a string
    return text


def _yaml_value(value):
    import json
    if isinstance(value, float):
        return _yaml_float(value)
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(_yaml_value(v) for v in value) + ']'
    if isinstance(value, str):
        return "''" if value == '' else (value if value.replace('_', '').replace('.', '')
                                         .replace('/', '').isalnum() else json.dumps(value))
    return json.dumps(value)


def yaml_text(header, sections, width=99):
    """Write a ROS parameter YAML of tables' defaults, each line commented with its meaning.

    Parameters
    ----------
    header : str
        Comment lines at the top (without ``#``).
    sections : iterable of (str, tuple of ParamSpec)
        Node name and its table.
    width : int, optional
        Line width the comments are wrapped to.
    """
    import textwrap
    lines = [f'# {line}' if line else '#' for line in header.splitlines()]
    for node, specs in sections:
        lines += [f'{node}:', '  ros__parameters:']
        for spec in specs:
            entry = f'    {spec.name}: {_yaml_value(spec.default)}'
            note = spec.description + choices_note(spec)
            pad = max(len(entry) + 2, 34)
            room = width - pad - 2
            wrapped = textwrap.wrap(note, max(room, 30))
            lines.append(entry.ljust(pad) + '# ' + wrapped[0])
            lines += [' ' * pad + '# ' + w for w in wrapped[1:]]
    return '\n'.join(lines) + '\n'
