"""What a system is: the descriptor every system folder exports (ROS-free).

A system (``ilc_ros/systems/<name>/``) holds everything that belongs to one paper's experiment:
its core (models, laws, memory format), its parameter tables (the one source of every setting),
its nodes, its batch run and its analysis. Its ``__init__.py`` exports ``SYSTEM``, a
:class:`SystemSpec` that the shared code reads: the experiment and sweep commands, the recorder
(which topics to record, with which type and QoS, and whose settings), ``setup.py`` (which
executables to install), the tests (which YAML to compare with which table, which modules must
be ROS-free).

Names in a spec are strings (``'module:attr'``, message type names, QoS profile names), so
reading the registry imports neither rclpy nor the system's nodes.

The contract a system meets is written here as :class:`typing.Protocol` classes and checked when
the registry loads the system (:meth:`SystemSpec.check`): its learning core
(:class:`LearningCore`), its memory (:class:`Memory`), its analysis module
(:class:`AnalysisModule`), its CLI module (:class:`CliModule`), and that each node's module runs
as ``python -m module`` (a ``main`` and an ``if __name__ == '__main__'`` guard: the experiment
starts nodes that way). A missing member is an error naming it.
"""

import ast
from dataclasses import dataclass, field
import importlib
import importlib.util
import inspect
from typing import Protocol

from ilc_ros import interface
from ilc_ros.core.errors import IlcConfigError
from ilc_ros.core.params import check_value, cross_check_of, spec_table, table_defaults

#: Seconds within which a controller must answer the first sample of a trial: the plant sends
#: it once more at half its ``command_timeout`` (default this) and aborts the trial after it.
FIRST_SAMPLE_DEADLINE = 2.0


class LearningCore(Protocol):
    """The core controller a controller node drives (ROS-free; see ilc_ros.core.trials).

    Its ``command``-like method is the system's own (called from the node's ``compute``);
    the trial machinery reads and calls exactly these members.
    """

    reference: object            # the trial's Reference (``n_samples``, ``fingerprint()``)
    iteration: int               # number of the next (or running) trial, 1-based
    in_trial: bool               # a trial is running
    next_sample: int             # sample awaited next (None outside a trial)
    missing_samples: int         # samples skipped in the running trial
    trial_ended: bool            # the last sample has been answered

    def begin_trial(self):
        """Start a trial (pending settings take effect here)."""

    def close_trial(self):
        """End the completed trial and return its record (learning comes later)."""

    def abort_trial(self):
        """Discard the running trial; what was learned stays."""

    def reset(self):
        """Forget what was learned (iteration 1)."""


class Memory(Protocol):
    """A controller's per-iteration memory (persisted by the system's load/save functions)."""

    iteration: int               # number of the next trial to run
    n_completed: int             # completed (learned) trials it holds


class AnalysisModule(Protocol):
    """A system's analysis module (``ilc_analyze`` calls these on a bag)."""

    def load(self, bag, allow_truncated=False):
        """Read the bag into the system's data."""

    def table(self, data):
        """Return the per-iteration table as text."""

    def claims(self, data):
        """Return the paper's claims as measured."""

    def format_claims(self, claims):
        """Return the claims as text."""

    def figure(self, data, path):
        """Draw the figure to ``path``; return the path."""

    def write_csv(self, data, path):
        """Write the per-iteration table as CSV."""


class CliModule(Protocol):
    """A system's CLI module (``ilc_experiment <system>`` calls these)."""

    def add_arguments(self, parser):
        """Add the system's own options."""

    def overrides(self, args):
        """Return ``{role: {param: value}}`` from the parsed options."""

    def progress_text(self, values):
        """Return the progress bar's text for one iteration's figures."""


def protocol_members(protocol):
    """Return the names a Protocol declares (annotations, methods, properties), sorted."""
    names = set(getattr(protocol, '__annotations__', {}))
    for name, value in vars(protocol).items():
        if not name.startswith('_') and (callable(value) or isinstance(value, property)):
            names.add(name)
    return sorted(names)


def missing_members(obj, protocol):
    """Return the members of ``protocol`` that ``obj`` (a class or a module) lacks.

    A class declares a member by defining it or by annotating it (an attribute set in
    ``__init__`` is annotated in the class body); a module by defining it.
    """
    annotated = set()
    if inspect.isclass(obj):
        for klass in obj.__mro__:
            annotated |= set(getattr(klass, '__annotations__', {}))
    return [name for name in protocol_members(protocol)
            if not hasattr(obj, name) and name not in annotated]


def _has_main_guard(module):
    """Whether ``module``'s source has ``main`` and an ``if __name__ == '__main__'`` guard."""
    found = importlib.util.find_spec(module)
    if found is None or not found.origin or not found.origin.endswith('.py'):
        return False
    with open(found.origin, encoding='utf-8') as f:
        tree = ast.parse(f.read(), found.origin)
    for node in tree.body:
        if isinstance(node, ast.If) and isinstance(node.test, ast.Compare):
            names = {getattr(n, 'id', None) for n in ast.walk(node.test)}
            values = {getattr(n, 'value', None) for n in ast.walk(node.test)}
            if '__name__' in names and '__main__' in values:
                return True
    return False


def load(target):
    """Import ``'package.module:attr'`` (or ``'package.module'``) and return the object."""
    module, _, attr = target.partition(':')
    obj = importlib.import_module(module)
    return getattr(obj, attr) if attr else obj


@dataclass(frozen=True)
class TopicSpec:
    """One topic of a system.

    Attributes
    ----------
    name : str
        Topic name, relative (resolved in the node's namespace) unless it starts with ``/``
        (only ``/clock``, which rclpy's time source listens to).
    msgtype : str
        Message type, ``pkg/msg/Type``.
    qos : str
        Name of a profile in :data:`ilc_ros.ros.qos.PROFILES`.
    publisher : str
        Role of the node that publishes it (``plant``, ``controller``, ...).
    description : str
        What it carries, with units.
    optional : bool
        Published only when a parameter enables it; recorded once it carries a message (a bag
        has no empty channel for it).
    """

    name: str
    msgtype: str
    qos: str
    publisher: str
    description: str
    optional: bool = False


@dataclass(frozen=True)
class NodeSpec:
    """One node of a system.

    Attributes
    ----------
    role : str
        ``plant``, ``controller`` or another role name (``features``).
    executable : str
        Console script and node name (system-prefixed, e.g. ``kuc1991_plant``).
    entry : str
        ``'module:function'`` of its ``main``.
    params : str
        ``'module:attr'`` of its parameter table (a :class:`~ilc_ros.core.params.ParamTable`,
        or a plain tuple of ParamSpec when no check across rows is needed).
    in_experiment : bool
        Whether ``ilc_experiment`` starts it.
    description : str
        One line for ``--help`` texts and the README.
    """

    role: str
    executable: str
    entry: str
    params: str
    in_experiment: bool = True
    description: str = ''

    @property
    def table(self):
        """Return the parameter table: a tuple of :class:`~ilc_ros.core.params.ParamSpec`."""
        return load(self.params)


@dataclass(frozen=True)
class SystemSpec:
    """The descriptor of one system (see the module docstring).

    Attributes
    ----------
    name : str
        Registry name (``kuc1991``); also the config file stem and the bag tag.
    title : str
        One line: paper and plant.
    nodes : tuple of NodeSpec
        Its nodes; the experiment starts those with ``in_experiment``.
    topics : tuple of TopicSpec
        Every topic its nodes publish, plus ``/clock``; the recorder records exactly these.
    sample_topic, command_topic : str
        The per-sample topics: the plant's output and the controller's answer (the experiment
        drains them before closing the bag).
    batch : str
        ``'module:function'`` of ``run(settings, iterations, progress=None) -> list of dict``,
        the in-process run of the same core objects (per-iteration figures).
    batch_many : str or None
        ``'module:function'`` of ``run_many(settings_list, iterations) -> list of lists``: several
        configurations run at once, each result equal to what ``batch`` gives for it (the
        sweep uses it; None: the system runs one configuration at a time).
    analysis : str
        Module with ``load(bag, allow_truncated=False)``, ``table(data)``, ``claims(data)``,
        ``format_claims(claims)``, ``figure(data, path)`` and ``write_csv(data, path)``.
    cli : str
        Module with ``add_arguments(parser)`` (the system's own experiment options),
        ``overrides(args) -> {role: {param: value}}`` and ``progress_text(values) -> str``.
    extra_tools : dict
        Further console scripts of the system: ``{executable: 'module:function'}``.
    ros_batch_rtol : float
        How closely a lockstep run over ROS reproduces the batch run's figures (relative): the
        messages' precision (float64 everywhere: rounding only; float32 fields: more).
    grid_topic : str or None
        Where a controller that frames its own trials (on a robot without the trial protocol)
        records the robot's states on the trials' grid; bags that have it are read from it,
        others from ``sample_topic``.
    validate : str or None
        ``'module:function'`` of ``validate(settings)``: the checks beyond the tables (a robot
        and a trajectory that load and fit each other), run by the tools before any node
        starts (IlcConfigError naming the problem).
    cores : tuple of str
        ``'module:Class'`` of each learning core its controller can run (checked against
        :class:`LearningCore`; none for a system without a learning controller).
    memories : tuple of str
        ``'module:Class'`` of each memory type (checked against :class:`Memory`).
    protocol : bool
        Whether the system runs the trial protocol: then the spec adds its topics itself
        (``/clock``, ``ilc/reference``, ``ilc/trial_status``, ``ilc/metrics``,
        ``ilc/metrics_values``; :func:`protocol_topics`) and a system declares only its own.
    """

    name: str
    title: str
    nodes: tuple
    topics: tuple
    sample_topic: str
    command_topic: str
    batch: str
    analysis: str
    cli: str
    batch_many: str = None
    extra_tools: dict = field(default_factory=dict)
    ros_batch_rtol: float = 1e-9
    grid_topic: str = None
    validate: str = None
    cores: tuple = ()
    memories: tuple = ()
    protocol: bool = True

    def __post_init__(self):
        if not self.protocol:
            return
        protocol = protocol_topics(self)
        # The protocol's own entries (a spec copied with dataclasses.replace) are dropped and
        # added again; a system's own entry under a protocol name is an error.
        same = {(t.name, t.msgtype, t.qos, t.publisher) for t in protocol}
        own = tuple(t for t in self.topics
                    if (t.name, t.msgtype, t.qos, t.publisher) not in same)
        clash = sorted({t.name for t in own} & {t.name for t in protocol})
        if clash:
            raise IlcConfigError(f'system {self.name} declares the protocol topics {clash} '
                                 'itself; the spec adds them (declare only its own topics)')
        clock, rest = protocol[0], protocol[1:]
        object.__setattr__(self, 'topics', (clock,) + own + rest)

    def check(self):
        """Check the system against the contract; return self (IlcConfigError naming gaps).

        Imports its core, analysis and CLI modules (ROS-free), never its nodes: a node's module
        is read as source for its ``__main__`` guard.
        """
        problems = []
        members = ([('learning core', t, LearningCore) for t in self.cores]
                   + [('memory', t, Memory) for t in self.memories]
                   + [('module', self.analysis, AnalysisModule), ('module', self.cli, CliModule)])
        for what, target, protocol in members:
            try:
                obj = load(target)
            except (ImportError, AttributeError) as exc:
                problems.append(f'{what} {target} cannot be loaded ({exc})')
                continue
            lack = missing_members(obj, protocol)
            if lack:
                problems.append(f'{what} {target} lacks {", ".join(lack)}')
        for node in self.nodes:
            module, _, func = node.entry.partition(':')
            if not _has_main_guard(module):
                problems.append(f'node module {module} ({node.executable}) has no '
                                "if __name__ == '__main__' guard calling main (the experiment "
                                'starts nodes with python -m)')
            node.table        # noqa: B018 -- its parameter table must import
        for role, topic in (('sample', self.sample_topic), ('command', self.command_topic)):
            if topic not in {t.name for t in self.topics}:
                problems.append(f'{role} topic {topic!r} is not among its topics')
        if problems:
            raise IlcConfigError(f'system {self.name} does not meet the contract: '
                                 + '; '.join(problems))
        return self

    @property
    def sample_topics(self):
        """Return the topics a bag's on-grid samples may be on, the first one present wins."""
        return (self.grid_topic, self.sample_topic) if self.grid_topic else self.sample_topic

    def topic_type(self, name):
        """Return the message type of topic ``name`` (``pkg/msg/Type``)."""
        return self.topic(name).msgtype

    @property
    def config_file(self):
        """Name of its parameter file in ``config/``."""
        return f'{self.name}.yaml'

    def config_text(self):
        """Return the parameter YAML of the tables' defaults (``config/<name>.yaml``).

        Every node's section and the recorder's, each line commented with its description;
        what ``scripts/make_config.py`` writes and what the tools generate when a system has
        no file in ``config/``.
        """
        import dataclasses

        from ilc_ros.core.params import RECORDER_PARAMS, yaml_text
        plant = self.node('plant').executable
        head = (f'{self.title}.\n'
                f'Generated from the parameter tables of system {self.name} by\n'
                'scripts/make_config.py; a test checks that the values equal the defaults.\n'
                'Sections are keyed /**/<node>: they apply in any namespace.\n'
                f'Use with:  {plant} --ros-args --params-file config/{self.name}.yaml  (and '
                'the other nodes)\n'
                f'           ilc_experiment {self.name} --params config/{self.name}.yaml\n'
                f'           ros2 launch ilc_ros system.launch.py system:={self.name} '
                'params_file:=...')
        text = yaml_text(head, [(f'/**/{n.executable}', n.table) for n in self.nodes])
        recorder = tuple(dataclasses.replace(s, default=self.name) if s.name == 'system' else s
                         for s in RECORDER_PARAMS)
        return text + yaml_text('', [('/**/trial_recorder', recorder)]).lstrip('#\n')

    def node(self, role):
        """Return the :class:`NodeSpec` of ``role``."""
        for spec in self.nodes:
            if spec.role == role:
                return spec
        raise KeyError(f'system {self.name} has no {role} node')

    @property
    def experiment_nodes(self):
        """Return the nodes ``ilc_experiment`` starts, in start order (controller before plant)."""
        order = {'controller': 0, 'plant': 2}
        return tuple(sorted((n for n in self.nodes if n.in_experiment),
                            key=lambda n: order.get(n.role, 1)))

    def topic(self, name):
        """Return the :class:`TopicSpec` named ``name``."""
        for spec in self.topics:
            if spec.name == name:
                return spec
        raise KeyError(f'system {self.name} has no topic {name}')

    def defaults(self):
        """Return ``{executable: {param: default}}`` of every node (the paper's settings)."""
        return {n.executable: table_defaults(n.table) for n in self.nodes}

    def settings(self, overrides=None):
        """Defaults with ``overrides`` (``{role or executable: {param: value}}``) applied.

        Every overridden value is checked against its row, and each overridden node's values
        against its table's check across rows (:class:`~ilc_ros.core.params.ParamTable`), the
        checks the node runs (IlcConfigError naming the node and the parameter), so a batch run
        accepts exactly what the node would.
        """
        out = self.defaults()
        touched = []
        for who, values in (overrides or {}).items():
            node = self._node_named(who)
            table = spec_table(node.table)
            for name, value in values.items():
                if name not in table:
                    raise IlcConfigError(f'{node.executable} has no parameter {name!r}; known: '
                                         f'{sorted(table)}')
                reason = check_value(table[name], value)
                if reason:
                    raise IlcConfigError(f'{node.executable}: {reason}')
                out[node.executable][name] = value
            if node not in touched:
                touched.append(node)
        for node in touched:
            cross = cross_check_of(node.table)
            reason = cross(out[node.executable]) if cross is not None else None
            if reason:
                raise IlcConfigError(f'{node.executable}: {reason}')
        return out

    def _node_named(self, who):
        for node in self.nodes:
            if who in (node.role, node.executable):
                return node
        raise IlcConfigError(f'system {self.name} has no node {who!r}; its nodes: '
                             f'{[n.executable for n in self.nodes]}')


def protocol_topics(system):
    """Return the trial protocol's topics of ``system`` (:mod:`ilc_ros.interface`), in order."""
    plant = next((n.executable for n in system.nodes if n.role == 'plant'), 'plant')
    ctrl = next((n.executable for n in system.nodes if n.role == 'controller'), 'controller')
    return (
        TopicSpec(interface.CLOCK, 'rosgraph_msgs/msg/Clock', 'stream', 'plant',
                  'sim time of every sample'),
        TopicSpec(interface.REFERENCE, 'trajectory_msgs/msg/JointTrajectory', 'reference',
                  'plant', "the trial's desired trajectory, one point per sample; stamp = trial "
                  'start'),
        TopicSpec(interface.TRIAL_STATUS, 'diagnostic_msgs/msg/DiagnosticArray', 'per_trial',
                  'plant', f'{plant}/trial (complete/aborted, with the reason) and {plant}/run'),
        TopicSpec(interface.METRICS, 'diagnostic_msgs/msg/DiagnosticArray', 'per_trial',
                  'controller', f'{ctrl}/iteration figures, {ctrl}/stop and other reports '
                  '(JSON values)'),
        TopicSpec(interface.METRICS_VALUES, 'std_msgs/msg/Float64MultiArray', 'per_trial',
                  'controller', 'the iteration figures as plottable numbers'),
        TopicSpec(interface.CONTROLLER_STATE, 'lifecycle_msgs/msg/State', 'latched',
                  'controller', f'{ctrl} lifecycle state (latched): the plant runs trials only '
                  'while it is active'),
    )
