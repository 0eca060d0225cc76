"""Parameter tables: every node parameter with its default, description, range and check.

A :class:`ParamSpec` row becomes a declared ROS parameter with a descriptor (description, range,
read-only flag). Checks return a reason naming the parameter, used both at start-up (the node
refuses to start) and for every later set (rclpy returns the reason, the old value stays).
The tables themselves live with their systems (``ilc_ros/systems/<name>/params.py``); this
module holds the row type, the one value check every table uses, and the timing rows every
plant shares. It never imports rclpy (the ROS descriptors are built in
:mod:`ilc_ros.ros.parameters`).
"""

from dataclasses import dataclass
import math


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: name, default (typed literal), description, constraints."""

    name: str
    default: object
    description: str
    read_only: bool = False
    low: float = None          # inclusive bounds for scalars (also put in the descriptor)
    high: float = None
    open_low: bool = False     # exclude ``low`` itself
    choices: tuple = None
    length: int = None         # exact length of an array parameter
    positive_elements: bool = False
    element_open_range: tuple = None


def check_value(spec, value):
    """Return None if ``value`` is valid for ``spec``, else a reason naming the parameter."""
    name = spec.name
    if isinstance(spec.default, (list, tuple)):
        sequence = isinstance(value, (list, tuple)) or (
            hasattr(value, '__len__') and not isinstance(value, (str, bytes)))
        values = list(value) if sequence else None
        if values is None:
            return f'{name} must be a list; got {value!r}'
        if spec.length is not None and len(values) != spec.length:
            return (f'{name} must have {spec.length} values (one per joint); '
                    f'got {len(values)}')
        if values and (not spec.default or isinstance(spec.default[0], float)):
            if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in values):
                return f'{name} must be finite numbers; got {list(values)}'
            if spec.positive_elements and any(v <= 0 for v in values):
                return f'{name} must be positive (every element > 0); got {list(values)}'
            if spec.element_open_range is not None:
                lo, hi = spec.element_open_range
                if any(not lo < v < hi for v in values):
                    return f'{name} must lie in ({lo}, {hi}); got {list(values)}'
            if spec.low is not None and any(v < spec.low for v in values):
                return f'{name} must be >= {spec.low}; got {list(values)}'
        return None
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


def trial_params(t_f, dt, n_trials, state_topic, command_topic):
    """Return the timing and trial-flow parameters every plant simulator has."""
    return (
        ParamSpec('t_f', t_f, 'Trial duration t_f (s); a whole number of samples dt.',
                  low=0.0, open_low=True, high=3600.0),
        ParamSpec('dt', dt, 'Sample (servo) period (s): the command is held over each sample.',
                  low=0.0, open_low=True, high=1.0),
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
        ParamSpec('memory_path', '', memory_text),
        ParamSpec('memory_mode', 'auto',
                  'auto: resume from memory_path if it exists, else start fresh; resume: the '
                  'file must exist; new: the file must not exist.',
                  choices=('auto', 'resume', 'new'), read_only=True),
        ParamSpec('pending_timeout', 5.0,
                  "Seconds (wall) a sample waits for its trial's reference, and a closed trial "
                  "for the plant's verdict, before it is dropped with an error.",
                  low=0.0, open_low=True, high=3600.0),
        ParamSpec('gap_timeout', 0.5,
                  'Seconds (wall) a sample ahead of the awaited one waits for the missing '
                  'samples before it is answered anyway (the trial is then not learned from); '
                  "keep it below the plant's command_timeout.",
                  low=0.0, open_low=True, high=3600.0),
    )


RECORDER_PARAMS = (
    ParamSpec('system', 'kuc1991', 'System whose topics and node settings are recorded (a name '
              'of the registry, ilc_ros.systems).', read_only=True),
    ParamSpec('bag_path', '', 'Bag folder to create (empty: bags/<time>_<system>).'),
    ParamSpec('chunk_size', 262144, 'MCAP chunk size (bytes).', low=1024, high=1 << 30),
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
            note = spec.description + (f' One of {list(spec.choices)}.' if spec.choices else '')
            pad = max(len(entry) + 2, 34)
            room = width - pad - 2
            wrapped = textwrap.wrap(note, max(room, 30))
            lines.append(entry.ljust(pad) + '# ' + wrapped[0])
            lines += [' ' * pad + '# ' + w for w in wrapped[1:]]
    return '\n'.join(lines) + '\n'
